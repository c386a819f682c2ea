"""Mutation fuzz of the opmloc command line (what a careless user or a corrupt file does):
valid inputs of the mini8 helmet (tests/data) are mutated one or two values at a time
(numbers scaled to extremes, strings replaced, keys deleted, arrays shortened, text
cut), and crb, couplings, localize, export, demodulate and track run on them.
The contract checked on every run: no signal, exit 0 or 2, a failure is one line
"opmloc: ..." and never an internal error, and an exit-0 output holds no NaN/inf/null.
Findings are printed (one per kind and command) with the inputs kept in build/clifuzz/find_K.

Usage: /usr/bin/python3 scripts/fuzz_cli.py [SECONDS=120] [SEED=1]   (exit 1 on a finding)"""
import json, os, random, shutil, subprocess, sys, time, re
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
B = os.environ.get("OPMLOC_BINARY", os.path.join(ROOT, "build", "opmloc"))
D = os.path.join(ROOT, "build", "clifuzz", "w")
T = float(sys.argv[1]) if len(sys.argv) > 1 else 120
shutil.rmtree(D, ignore_errors=True); os.makedirs(D)
if not os.path.exists(B): sys.exit(f"fuzz_cli: {B} not found (build first)")
data = os.path.join(ROOT, "tests", "data")
subprocess.run([B, "simulate", "--layout", f"{data}/mini8_true_layout.json", "--duration-per-source", "0.2", "--output", f"{D}/rec0"], capture_output=True)
subprocess.run([B, "localize", "--layout", f"{data}/mini8_nominal_layout.json", "--couplings", f"{data}/mini8_couplings_noisy.json", "--output", f"{D}/p0.json"], capture_output=True)
seeds = {"layout": open(f"{data}/mini8_nominal_layout.json").read(), "couplings": open(f"{data}/mini8_couplings_exact.json").read(),
         "poses": open(f"{D}/p0.json").read(), "recjson": open(f"{D}/rec0/recording.json").read()}
rng = random.Random(int(sys.argv[2]) if len(sys.argv) > 2 else 1)
NUMS = ["1e400", "-1e400", "1e308", "-1", "0", "1e-308", "NaN", "null", "\"x\"", "[]", "{}", "true", "3.5", "999999999999"]
def mutate_json(text):
    try:
        j = json.loads(text)
    except Exception:
        return text
    paths = []
    def collect(x, path):
        paths.append(path)
        if isinstance(x, dict):
            for k in x: collect(x[k], path + [k])
        elif isinstance(x, list):
            for i, v in enumerate(x[:50]): collect(v, path + [i])
    collect(j, [])
    for _ in range(rng.randint(1, 2)):
        path = rng.choice(paths[1:]) if len(paths) > 1 else []
        parent = j
        try:
            for k in path[:-1]: parent = parent[k]
            key = path[-1]; cur = parent[key]
        except Exception:
            continue
        r = rng.random()
        if isinstance(cur, (int, float)) and not isinstance(cur, bool) and r < 0.6:
            parent[key] = cur * rng.choice([1e6, -1, 0, 1e-6, 1e300, 1.001, 2, 0.5])
        elif isinstance(cur, str) and r < 0.5:
            parent[key] = rng.choice(["", "S001", "S002", "\t", "é", "x" * 300, "NOPE"])
        elif isinstance(cur, list) and cur and r < 0.5:
            if rng.random() < 0.5: cur.pop(rng.randrange(len(cur)))
            else: cur.append(cur[0])
        elif r < 0.75 and isinstance(parent, dict):
            del parent[key]
        else:
            parent[key] = json.loads(rng.choice(NUMS).replace("NaN", "null"))
    s = json.dumps(j)
    if rng.random() < 0.05:  # textual mutation
        p = rng.randrange(len(s)); s = s[:p] + rng.choice(NUMS + [",", "]", "}", "\"", ""]) + s[p + rng.randint(0, 3):]
    return s
ARGS = {"--window": ["abc", "-1", "0", "1e300", "nan"], "--noise-density": ["inf", "nan", "-1", "1e-13"],
        "--max-iterations": ["-1", "0", "1", "abc"], "--harmonics": ["-1", "100"], "--poly-degree": ["-5", "2"]}
rcs = {}; bad = []; runs = 0; t0 = time.time()
nan_re = re.compile(r"\bNaN\b|\bnull\b|\binf\b|\bnan\b")
while time.time() - t0 < T:
    k = rng.randrange(6); out = f"{D}/out_{runs}"
    lay = f"{D}/L.json"; open(lay, "w").write(mutate_json(seeds["layout"]) if rng.random() < 0.3 else seeds["layout"])
    extra = []
    if rng.random() < 0.3:
        f = rng.choice(list(ARGS)); extra = [f, rng.choice(ARGS[f])]
    if k == 0: cmd = [B, "crb", "--layout", lay] + [a for a in extra if a]; outf = None
    elif k == 1:
        c = f"{D}/C.json"; open(c, "w").write(mutate_json(seeds["couplings"]))
        cmd = [B, "localize", "--layout", lay, "--couplings", c, "--output", out + ".json"] + rng.choice([[], ["--method", "patent"], ["--calibrate", "gains"]]); outf = out + ".json"
    elif k == 2:
        p = f"{D}/P.json"; open(p, "w").write(mutate_json(seeds["poses"]))
        fmt = rng.choice(["fil", "spm", "fieldtrip"]); cmd = [B, "export", "--poses", p, "--format", fmt, "--output", out + "_positions.tsv"]; outf = None
    elif k == 3:
        r = f"{D}/rec"; shutil.rmtree(r, ignore_errors=True); shutil.copytree(f"{D}/rec0", r)
        open(f"{r}/recording.json", "w").write(mutate_json(seeds["recjson"]))
        cmd = [B, "demodulate", r, "--output", out + ".json"] + ([] if not extra or extra[0] not in ("--harmonics", "--poly-degree") else extra); outf = out + ".json"
    elif k == 4:
        r = f"{D}/rec"; shutil.rmtree(r, ignore_errors=True); shutil.copytree(f"{D}/rec0", r)
        open(f"{r}/recording.json", "w").write(mutate_json(seeds["recjson"]))
        cmd = [B, "track", "--layout", lay, "--recording", r, "--output", out + ".tsv"]; outf = out + ".tsv"
    else:
        cmd = [B, "couplings", "--layout", lay, "--output", out + ".json"] + ([] if not extra or extra[0] != "--noise-density" else extra); outf = out + ".json"
    try:
        pr = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    except subprocess.TimeoutExpired:
        bad.append(("timeout", cmd)); continue
    runs += 1; rcs[(cmd[1], pr.returncode)] = rcs.get((cmd[1], pr.returncode), 0) + 1
    err = pr.stderr
    if pr.returncode not in (0, 2): bad.append((f"exit {pr.returncode}", cmd, err[-300:]))
    elif pr.returncode == 2:
        lines = [l for l in err.splitlines() if l.strip()]
        if len(lines) != 1 or not lines[0].startswith("opmloc: ") or "internal error" in err:
            bad.append(("message", cmd, err[-300:]))
    elif outf and os.path.exists(outf):
        txt = open(outf, errors="replace").read()
        if nan_re.search(txt) and not outf.endswith(".tsv"):
            # JSON null is legitimate in a few keys (e.g. optional values); report for review
            m = nan_re.search(txt); bad.append(("nan/null", cmd, txt[max(0, m.start() - 80):m.end() + 40]))
        elif outf.endswith(".tsv") and re.search(r"\bnan\b|\binf\b", txt, re.I):
            bad.append(("nan in tsv", cmd, ""))
            keep = os.path.join(ROOT, "build", "clifuzz", f"find_{len(bad)}"); shutil.rmtree(keep, ignore_errors=True); os.makedirs(keep)
            shutil.copy(lay, keep); shutil.copy(outf, keep + "/out.tsv")
            if os.path.exists(f"{D}/rec/recording.json"): shutil.copy(f"{D}/rec/recording.json", keep)
    for f in os.listdir(D):
        if f.startswith("out_"): os.remove(os.path.join(D, f))
print(f"runs {runs}, findings {len(bad)}", sorted(rcs.items()))
seen = set()
for b in bad:
    key = (b[0], b[1][1])
    if key in seen: continue
    seen.add(key); print(b[0], " ".join(b[1][1:])[:200], "|", (b[2] if len(b) > 2 else "")[:300].replace("\n", " / "))
sys.exit(1 if bad else 0)
