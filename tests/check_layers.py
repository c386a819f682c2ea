#!/usr/bin/python3
"""The layering rules of docs/architecture.md, checked on the sources (no compiler).

- The model and estimation layers (src/estimation, src/network, src/tracking,
  src/diagnosis) never see JSON, not even through a header they include: no
  nlohmann/json.hpp and no io/json_util.h in the transitive closure of their
  project includes.
- Command-line flag text ("--...") only in src/cli.
- No fault or status kind compared as a string (`kind == "`).

Usage: check_layers.py SRC_DIR. Prints every violation with the include chain and
exits 1 if there is any.
"""
import re
import sys
from pathlib import Path

INCLUDE = re.compile(r'^\s*#\s*include\s*([<"])([^>"]+)[>"]', re.M)
CORE = ("estimation", "network", "tracking", "diagnosis")
FORBIDDEN = ("io/json_util.h", "nlohmann/json.hpp", "nlohmann/json_fwd.hpp")


def includes(path, src):
    """Project headers (resolved under src) and system headers a file includes."""
    text = path.read_text(encoding="utf-8", errors="replace")
    out = []
    for kind, name in INCLUDE.findall(text):
        if kind == '"' and (src / name).is_file():
            out.append(name)
        else:
            out.append(name)
    return out


def chain_to_forbidden(start, src, memo):
    """The include chain from `start` (a path relative to src) to a forbidden header, or None."""
    stack = [(start, [start])]
    seen = {start}
    while stack:
        name, chain = stack.pop()
        for inc in memo.setdefault(name, includes(src / name, src)):
            if inc in FORBIDDEN:
                return chain + [inc]
            if inc not in seen and (src / inc).is_file():
                seen.add(inc)
                stack.append((inc, chain + [inc]))
    return None


def main():
    src = Path(sys.argv[1] if len(sys.argv) > 1 else "src").resolve()
    problems = []
    memo = {}
    for layer in CORE:
        for f in sorted((src / layer).glob("*.[ch]*")):
            rel = f.relative_to(src).as_posix()
            chain = chain_to_forbidden(rel, src, memo)
            if chain:
                problems.append("JSON reaches the %s layer: %s" % (layer, " -> ".join(chain)))
    for f in sorted(src.rglob("*.[ch]*")):
        rel = f.relative_to(src).as_posix()
        text = f.read_text(encoding="utf-8", errors="replace")
        for n, line in enumerate(text.splitlines(), 1):
            code = line.split("//")[0]
            if not rel.startswith("cli/") and re.search(r'"--[a-z]', code):
                problems.append("%s:%d: flag text outside src/cli: %s" % (rel, n, line.strip()))
            if re.search(r'kind\s*==\s*"', code):
                problems.append("%s:%d: a kind compared as a string: %s" % (rel, n, line.strip()))
    for p in problems:
        print(p)
    print("%d violation(s) of the layering rules" % len(problems))
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
