#include "planning/plan.h"
#include "physics/scalar.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

#include "acquisition/coupling_simulator.h"
#include "estimation/crb.h"
#include "estimation/measurement_graph.h"
#include "math/statistics.h"
#include "io/file_util.h"

namespace opmloc {

void PlanOptions::validate() const {
  auto positive = [](double v, const char* what) {
    if (!(v > 0) || !std::isfinite(v)) throw InputError(std::string(what) + ": must be positive");
  };
  positive(target_position, "target_position");
  positive(target_axis, "target_axis");
  // A unit slip (100 for 100 um, 0.1 for 0.1 deg) would plan for nothing: refused.
  if (target_position > 0.05)
    throw InputError(strformat("target_position: %g m is no localization target; expected metres (100e-6 for 100 um)",
                               target_position));
  if (target_axis > 0.5)
    throw InputError(strformat("target_axis: %g rad is no sensing-axis target; expected radians (1.745e-3 for 0.1 deg)",
                               target_axis));
  positive(noise_density, "noise_density");
  positive(sample_rate, "sample_rate");
  positive(linear_range, "linear_range");
  positive(zone_radius, "zone_radius");
  if (!(corner_frequency >= 0)) throw InputError("corner_frequency: must be >= 0");
  if (!(settle >= 0) || settle > 1) throw InputError("settle: expected 0 to 1 s");
  if (!(min_amplitude > 0) || min_amplitude > 1) throw InputError("min_amplitude: expected (0, 1]");
  if (!(headroom > 0) || headroom > 1) throw InputError("headroom: expected (0, 1]");
  if (!(bandwidth >= 0)) throw InputError("bandwidth: must be >= 0 (0: flat)");
  if (!(max_duration >= 0)) throw InputError("max_duration: must be >= 0 (0: none)");
  if (!(confidence == 0 || (confidence >= 0.5 && confidence < 1)))
    throw InputError("confidence: expected a probability in [0.5, 1) (0: the bound)");
  if (!(carrier_lo > 0) || !(carrier_hi > carrier_lo) || carrier_hi >= 0.5 * sample_rate)
    throw InputError("carrier_range: expected 0 < LO < HI < sample_rate / 2");
  if (!(band_lo >= 0) || !(band_hi >= band_lo)) throw InputError("band: expected 0 <= LO <= HI");
  if (ambient != "shielded" && ambient != "unshielded" && ambient != "none")
    throw InputError("ambient: expected shielded, unshielded or none");
  if (harmonics < 0 || harmonics > 50) throw InputError("harmonics: expected 0 to 50");
  if (max_evaluations < 1) throw InputError("max_evaluations: must be at least 1");
}

namespace {

// A group: emitters (sensor indices) that emit together, each with its carriers.
struct Group {
  std::vector<int> emitters;
  std::vector<std::vector<double>> carriers;  // [emitter][coil]
  std::vector<double> amplitude;              // [emitter], relative to the nominal current
  std::vector<std::vector<double>> extra_carriers;  // fixed sources and head coils
  double window = 0;                          // s, fitted (after the settling)
  std::vector<char> sits_out;                 // [sensor]: beyond its range in this group, not a receiver
};

struct Program {
  int emitters = 0, coils = 0;
  std::vector<Group> groups;
  double duration(double settle) const {
    double t = 0;
    for (const auto& g : groups) t += settle + g.window;
    return t;
  }
};

// Sensors with at least two coils and measure axes, in farthest-point order from the
// one nearest the centroid: the first E spread evenly over the helmet.
std::vector<int> emitter_order(const Layout& L) {
  std::vector<int> cand;
  Vec3d c = Vec3d::Zero();
  for (int i = 0; i < L.num_sensors(); ++i)
    if (L.sensors()[i].model.m() >= 2 && L.sensors()[i].model.n() > 0) {
      cand.push_back(i);
      c += L.sensors()[i].pose.position;
    }
  if (cand.size() < 2) throw InputError("layout: fewer than two sensors with coils and measure axes: nothing to plan");
  c /= static_cast<double>(cand.size());
  auto pos = [&](int i) { return L.sensors()[i].pose.position; };
  std::vector<int> order;
  std::vector<double> dmin(cand.size(), std::numeric_limits<double>::infinity());
  size_t next = 0;
  for (size_t k = 1; k < cand.size(); ++k)
    if ((pos(cand[k]) - c).norm() < (pos(cand[next]) - c).norm()) next = k;
  for (size_t it = 0; it < cand.size(); ++it) {
    order.push_back(cand[next]);
    const Vec3d p = pos(cand[next]);
    dmin[next] = -1;
    size_t best = 0;
    double bd = -2;
    for (size_t k = 0; k < cand.size(); ++k) {
      if (dmin[k] < 0) continue;
      dmin[k] = std::min(dmin[k], (pos(cand[k]) - p).norm());
      if (dmin[k] > bd) { bd = dmin[k]; best = k; }
    }
    next = best;
  }
  return order;
}

// k groups of the emitters: each in turn joins the group (with room) whose nearest
// member is farthest away, so that near emitters are in different groups and measure
// each other.
std::vector<std::vector<int>> colour(const Layout& L, const std::vector<int>& emitters, int k) {
  std::vector<std::vector<int>> g(k);
  const size_t cap = (emitters.size() + k - 1) / k;
  for (int e : emitters) {
    int best = -1;
    double bd = -1;
    for (int q = 0; q < k; ++q) {
      if (g[q].size() >= cap) continue;
      double d = std::numeric_limits<double>::infinity();
      for (int o : g[q]) d = std::min(d, (L.sensors()[o].pose.position - L.sensors()[e].pose.position).norm());
      if (d > bd + 1e-12) { bd = d; best = q; }
    }
    g[best].push_back(e);
  }
  return g;
}

// The carriers of a grid of spacing df in the usable band, clear of the band of interest
// and of the line harmonics (guard in grid steps), at least three cycles per window.
std::vector<double> carrier_grid(const PlanOptions& o, double df) {
  const double guard = (o.ambient == "unshielded" ? 2.5 : 1.0) * df;
  std::vector<double> out;
  const double lo = std::max(o.carrier_lo, 3.0 * df);
  for (long i = static_cast<long>(std::ceil(lo / df - 1e-9)); i * df <= o.carrier_hi + 1e-9; ++i) {
    const double f = i * df;
    if (o.band_hi > 0 && f >= o.band_lo - 2 * df && f <= o.band_hi + 2 * df) continue;
    bool clear = true;
    for (int h = 1; h <= o.harmonics && clear; ++h) clear = std::abs(f - h * o.line_frequency) >= guard - 1e-9;
    if (clear) out.push_back(f);
  }
  return out;
}

// The shortest window (whole samples, whole milliseconds) whose grid holds `need` carriers,
// stretched by `stretch`.
double group_window(const PlanOptions& o, int need, double stretch) {
  const double usable = o.carrier_hi - o.carrier_lo;
  double T = std::max(0.05, need / usable);
  for (int it = 0; it < 10000 && static_cast<int>(carrier_grid(o, 1.0 / T).size()) < need; ++it) T += 0.001;
  if (static_cast<int>(carrier_grid(o, 1.0 / T).size()) < need)
    throw InputError("carrier_range: too narrow for " + std::to_string(need) + " carriers at once");
  return std::round(T * stretch * 1000.0) / 1000.0;
}

int extra_coils(const Layout& L) {
  int n = 0;
  for (const auto& e : L.sources()) n += e.model.m();
  for (const auto& e : L.head_coils()) n += e.model.m();
  return n;
}

// Carriers of one group: coil j of emitter i at grid[i + j E_g] (each emitter low, mid
// and high in the band: what separates a receiver's bandwidth from its delay), then the
// fixed sources' and head coils' coils.
void assign_carriers(const Layout& L, const PlanOptions& o, int coils, Group* g) {
  const std::vector<double> all = carrier_grid(o, 1.0 / g->window);
  const size_t E = g->emitters.size();
  // A stretched window has a finer grid than its carriers need: spread them over the band.
  const size_t need = E * coils + static_cast<size_t>(extra_coils(L));
  std::vector<double> grid;
  for (size_t k = 0; k < need; ++k) grid.push_back(all[k * all.size() / need]);
  g->carriers.assign(E, std::vector<double>(coils));
  for (size_t i = 0; i < E; ++i)
    for (int j = 0; j < coils; ++j) g->carriers[i][j] = grid[i + j * E];
  size_t next = E * coils;
  g->extra_carriers.clear();
  auto add = [&](const Element& e) {
    std::vector<double> c;
    for (int j = 0; j < e.model.m(); ++j) c.push_back(grid[next++]);
    g->extra_carriers.push_back(c);
  };
  for (const auto& e : L.sources()) add(e);
  for (const auto& e : L.head_coils()) add(e);
}

bool emitting(const Group& g, int sensor) {
  return std::find(g.emitters.begin(), g.emitters.end(), sensor) != g.emitters.end();
}

// A receiver of the group: not emitting, with measure axes, within its range.
bool receives(const Layout& L, const Group& g, int r) {
  return !emitting(g, r) && L.sensors()[r].model.n() > 0 && (g.sits_out.empty() || !g.sits_out[r]);
}

// Amplitudes: every receiver channel's predicted peak (the sum of the group's field
// amplitudes on it) within headroom x linear range; the emitters that make a channel
// exceed it turned down together, a few rounds, never below `min_amplitude`: a receiver
// still beyond the range then sits out the group (its nearest emitter's pair is lost, the
// others keep their signal).
void scale_amplitudes(const Layout& L, const PlanOptions& o, int coils, Group* g) {
  const size_t E = g->emitters.size();
  g->amplitude.assign(E, 1.0);
  g->sits_out.assign(L.num_sensors(), 0);
  const double limit = o.headroom * o.linear_range;
  std::vector<std::vector<Eigen::VectorXd>> c(L.num_sensors());  // [receiver][emitter]: per axis sum |C|
  for (int r = 0; r < L.num_sensors(); ++r) {
    if (emitting(*g, r) || L.sensors()[r].model.n() == 0) continue;
    for (size_t i = 0; i < E; ++i) {
      const auto C = element_coupling(L.sensors()[g->emitters[i]], L.sensors()[r], FieldModel::kExact);
      c[r].push_back(C.leftCols(coils).cwiseAbs().rowwise().sum());
    }
  }
  for (int round = 0; round < 12; ++round) {
    bool changed = false;
    for (int r = 0; r < L.num_sensors(); ++r) {
      if (c[r].empty() || g->sits_out[r]) continue;
      for (int a = 0; a < c[r][0].size() && !g->sits_out[r]; ++a) {
        double S = 0;
        for (size_t i = 0; i < E; ++i) S += g->amplitude[i] * c[r][i](a);
        if (S <= limit * (1 + 1e-9)) continue;
        bool lowered = false;
        for (size_t i = 0; i < E; ++i)
          if (g->amplitude[i] * c[r][i](a) >= 0.1 * S && g->amplitude[i] > o.min_amplitude) {
            g->amplitude[i] = std::max(o.min_amplitude, g->amplitude[i] * limit / S);
            lowered = true;
          }
        if (!lowered) g->sits_out[r] = 1;
        changed = true;
      }
    }
    if (!changed) break;
  }
}

Program make_program(const Layout& L, const PlanOptions& o, const std::vector<int>& order, int E, int coils, int k,
                     double stretch) {
  Program p;
  p.emitters = E;
  p.coils = coils;
  const std::vector<int> chosen(order.begin(), order.begin() + E);
  for (auto& members : colour(L, chosen, k)) {
    Group g;
    g.emitters = members;
    g.window = group_window(o, static_cast<int>(members.size()) * coils + extra_coils(L), stretch);
    p.groups.push_back(std::move(g));
  }
  return p;
}

// Carriers and amplitudes (the costly part) only for the programs whose bound is computed.
void complete(const Layout& L, const PlanOptions& o, Program* p) {
  for (auto& g : p->groups) {
    assign_carriers(L, o, p->coils, &g);
    scale_amplitudes(L, o, p->coils, &g);
  }
}

// Per entry variance of a coupling fitted over `window` at carrier f and amplitude a.
double entry_variance(const PlanOptions& o, double f, double a, double window) {
  const double corner = o.corner_frequency > 0 ? 1.0 + o.corner_frequency / f : 1.0;
  const double lowpass = o.bandwidth > 0 ? 1.0 + (f / o.bandwidth) * (f / o.bandwidth) : 1.0;
  return o.noise_density * o.noise_density * corner * lowpass / (window * a * a);
}

Measurement predicted(const Layout& L, const PlanOptions& o, EmitterRef src, int r, const std::vector<double>& f,
                      double a, double window) {
  Measurement m;
  m.source = L.element(src).id;
  m.receiver = L.sensors()[r].id;
  m.source_ref = src;
  m.receiver_ref = SensorIndex(r);
  const int n = L.sensors()[r].model.n(), mm = static_cast<int>(f.size());
  m.coupling = Eigen::MatrixXd::Zero(n, mm);
  m.covariance = Eigen::MatrixXd::Zero(n * mm, n * mm);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < mm; ++j) m.covariance(i * mm + j, i * mm + j) = entry_variance(o, f[j], a, window);
  m.frequency = f;
  return m;
}

// The couplings a program yields (values zero: only the design matters), each with the
// demodulator's sigma for its fit.
CouplingSet predicted_couplings(const Layout& L, const PlanOptions& o, const Program& p) {
  CouplingSet set;
  for (const auto& g : p.groups) {
    for (size_t i = 0; i < g.emitters.size(); ++i) {
      const Element& e = L.sensors()[g.emitters[i]];
      for (int r = 0; r < L.num_sensors(); ++r)
        if (receives(L, g, r) && (L.sensors()[r].pose.position - e.pose.position).norm() <= o.zone_radius)
          set.measurements.push_back(
              predicted(L, o, EmitterRef::of(SensorIndex(g.emitters[i])), r, g.carriers[i], g.amplitude[i], g.window));
    }
    size_t x = 0;
    auto extra = [&](EmitterRef ref) {
      for (int r = 0; r < L.num_sensors(); ++r)
        if (receives(L, g, r))
          set.measurements.push_back(predicted(L, o, ref, r, g.extra_carriers[x], 1.0, g.window));
      ++x;
    };
    for (int s = 0; s < L.num_sources(); ++s) extra(EmitterRef::of(SourceIndex(s)));
    for (int h = 0; h < L.num_head_coils(); ++h) extra(EmitterRef::of(HeadCoilIndex(h)));
  }
  return set;
}

CrbOptions crb_options(const PlanOptions& o) {
  CrbOptions co;
  co.noise_density = o.noise_density;
  co.max_distance = o.zone_radius;
  co.calibration = o.calibration;
  return co;
}

// With calibration, the position bound of the same program when one emitter's model is
// exact: what the common scale of all gains and moments (fixed only by the priors and
// the near field) adds to the bound. That scale is one number shared by every sensor, so
// where it dominates, one acquisition's RMS error scatters like |z| around the bound.
double position_bound_with_scale_known(const Layout& L, const PlanOptions& o, const Program& p) {
  CrbOptions co = crb_options(o);
  co.trusted = {SensorIndex(p.groups.front().emitters.front())};
  return acquisition_crb(L, MeasurementGraph::build(L, predicted_couplings(L, o, p)), co).rms_position;
}

// One acquisition's RMS position error (PlanCandidate): the square root of a weighted
// chi^2 over the bound's position modes.
// weights: the bound's position modes over the number of ok sensors (evaluate()). The
// draws (~0.1 s on 128 sensors) are taken for the chosen program, and for every candidate
// only when a confidence needs its quantile.
void single_run_spread(const PlanOptions& o, const std::vector<double>& weights, PlanCandidate* c) {
  if (!std::isfinite(c->rms_position)) return;
  const WeightedChiSquare rms2(weights);
  c->rms_position_low = std::sqrt(rms2.quantile(0.05));
  c->rms_position_high = std::sqrt(rms2.quantile(0.95));
  c->position_target_probability = rms2.cdf(o.target_position * o.target_position);
  c->position_figure = o.confidence > 0 ? std::sqrt(rms2.quantile(o.confidence)) : c->rms_position;
}

// The bound of a program; *weights: its position modes over the ok sensors (the spread).
void evaluate(const Layout& L, const PlanOptions& o, const Program& p, PlanCandidate* c, std::vector<double>* weights) {
  const MeasurementGraph graph = MeasurementGraph::build(L, predicted_couplings(L, o, p));
  CrbOptions co = crb_options(o);
  co.position_modes = true;
  const CrbResult r = acquisition_crb(L, graph, co);
  int ok = 0;
  for (const auto& e : r.sensors) ok += e.ok();
  weights->assign(r.position_modes.data(), r.position_modes.data() + r.position_modes.size());
  for (double& x : *weights) x /= std::max(1, ok);
  c->rms_position = c->position_figure = r.rms_position;
  if (ok == 0) {  // a program that localizes no sensor meets no target
    c->rms_position = c->position_figure = c->rms_position_low = c->rms_position_high =
        std::numeric_limits<double>::infinity();
    c->position_target_probability = 0;
  } else if (o.confidence > 0) {
    single_run_spread(o, *weights, c);
  }
  // Without the calibration the sensing axes turn with the sensor: two of the three
  // orientation components tilt an axis.
  c->rms_sensing_axis = o.calibration == CalibrationLevel::kFull ? r.rms_sensing_axis : r.rms_orientation * std::sqrt(2.0 / 3.0);
  c->evaluated = true;
  c->targets_met = c->position_figure <= o.target_position && c->rms_sensing_axis <= o.target_axis;
}

// The schedule: groups one after the other, each emitter's span over its group (the
// settling, then the window), Schroeder phases across the group's carriers.
ScheduleFile to_schedule(const Layout& L, const PlanOptions& o, const Program& p) {
  ScheduleFile s;
  double t = 0;
  for (const auto& g : p.groups) {
    const double t1 = t + o.settle + g.window;
    int q = 0;
    const int total = static_cast<int>(g.emitters.size()) * p.coils + extra_coils(L);
    auto span = [&](const Element& e, const std::vector<double>& f, double a) {
      ScheduleFile::TimedSpan sp;
      sp.source = e.id;
      sp.t_start = t;
      sp.t_stop = t1;
      for (int r = 0; r < L.num_sensors(); ++r)
        if (receives(L, g, r) && L.sensors()[r].id != e.id &&
            (!e.is_sensor() || (L.sensors()[r].pose.position - e.pose.position).norm() <= o.zone_radius))
          sp.receivers.push_back(L.sensors()[r].id);
      for (size_t j = 0; j < f.size(); ++j, ++q) {
        ScheduleFile::TimedDrive d;
        d.drive.coil = static_cast<int>(j);
        d.drive.frequency = f[j];
        d.drive.phase = std::remainder(kTwoPi / 2 * q * static_cast<double>(q) / total, kTwoPi);
        d.drive.nominal_current = e.model.coils[j].current;
        d.drive.amplitude = a * e.model.coils[j].current;
        d.t_start = t;
        d.t_stop = t1;
        sp.drives.push_back(d);
      }
      s.timed.push_back(std::move(sp));
    };
    for (size_t i = 0; i < g.emitters.size(); ++i) span(L.sensors()[g.emitters[i]], g.carriers[i], g.amplitude[i]);
    size_t x = 0;
    for (const auto& e : L.sources()) span(e, g.extra_carriers[x++], 1.0);
    for (const auto& e : L.head_coils()) span(e, g.extra_carriers[x++], 1.0);
    t = t1;
  }
  return s;
}

struct Trial {
  PlanCandidate c;
  double stretch = 1;
  std::vector<double> weights;  // the bound's position modes / N (evaluate())
  double excess() const {  // how far the bound is from the targets (<= 1: met)
    return std::max(c.position_figure / target_position, c.rms_sensing_axis / target_axis);
  }
  double target_position = 1, target_axis = 1;
  bool dropped = false;  // stretching it made no progress: the priors floor its bound
};

// Every subset size E (the whole array down to a quarter) in three groups (two for tiny
// arrays: the groups' settling and the emitters that cannot hear each other weigh
// against more), with its shortest duration, in order of time.
std::vector<Trial> candidates(const Layout& L, const PlanOptions& o, const std::vector<int>& order) {
  const int N = static_cast<int>(order.size());
  int coils = 3;
  for (int i : order) coils = std::min(coils, L.sensors()[i].model.m());
  std::vector<Trial> out;
  for (double f : {0.25, 0.3333, 0.375, 0.5, 0.75, 1.0}) {
    const int E = std::max(2, static_cast<int>(std::lround(f * N)));
    if (!out.empty() && out.back().c.emitters == E) continue;
    Trial t;
    t.c.emitters = E;
    t.c.coils = coils;
    t.c.groups = std::min(3, E);
    t.c.duration = make_program(L, o, order, E, coils, t.c.groups, 1.0).duration(o.settle);
    t.target_position = o.target_position;
    t.target_axis = o.target_axis;
    out.push_back(t);
  }
  std::stable_sort(out.begin(), out.end(), [](const Trial& a, const Trial& b) { return a.c.duration < b.c.duration; });
  return out;
}

void log_trial(const PlanOptions& o, const Trial& t) {
  if (!o.log) return;
  const std::string one = o.confidence > 0
                              ? strformat(" (one acquisition at %.0f %%: %.1f um)", 100 * o.confidence, t.c.position_figure * 1e6)
                              : std::string();
  o.log(strformat("  %3d emitters x %d coils in %d groups: %6.3f s -> position %.1f um%s, sensing axis %.4f deg%s",
                  t.c.emitters, t.c.coils, t.c.groups, t.c.duration, t.c.rms_position * 1e6, one.c_str(),
                  t.c.rms_sensing_axis * 180 / kPi, t.c.targets_met ? "  (targets met)" : ""));
}

Trial run_trial(const Layout& L, const PlanOptions& o, const std::vector<int>& order, Trial t, PlanResult* res) {
  Program p = make_program(L, o, order, t.c.emitters, t.c.coils, t.c.groups, t.stretch);
  complete(L, o, &p);
  t.c.duration = p.duration(o.settle);
  evaluate(L, o, p, &t.c, &t.weights);
  log_trial(o, t);
  res->tried.push_back(t.c);
  return t;
}

// The duration a trial would need, from the bound falling as T^-1/2 where the couplings
// dominate the priors (an optimistic guess: the search evaluates it).
double needed(const Trial& t) { return t.c.duration * std::max(1.0, t.excess() * t.excess()); }

// The shortest program meeting the targets: the subset sizes in order of time at their
// shortest windows; when none meets them, the one whose stretch looks cheapest is
// stretched and evaluated again, a few rounds (the priors floor the bound: a subset that
// cannot reach the targets at any length gives way to a larger one).
Trial search_fastest(const Layout& L, const PlanOptions& o, const std::vector<int>& order, PlanResult* res) {
  std::vector<Trial> all;
  for (const Trial& c : candidates(L, o, order)) {
    if (static_cast<int>(res->tried.size()) >= o.max_evaluations) break;
    all.push_back(run_trial(L, o, order, c, res));
    if (all.back().c.targets_met) return all.back();
  }
  Trial best = all.front();
  for (const Trial& t : all)
    if (t.excess() < best.excess()) best = t;
  for (int round = 0; round < 6 && static_cast<int>(res->tried.size()) < o.max_evaluations + 6; ++round) {
    auto pick = std::min_element(all.begin(), all.end(), [](const Trial& a, const Trial& b) { return needed(a) < needed(b); });
    Trial next = *pick;
    next.stretch *= std::min(20.0, 1.05 * needed(next) / next.c.duration);
    next = run_trial(L, o, order, next, res);
    next.dropped = next.excess() >= pick->excess() * 0.98;
    if (next.c.targets_met) return next;
    if (next.excess() < best.excess()) best = next;
    *pick = next;
    all.erase(std::remove_if(all.begin(), all.end(), [](const Trial& t) { return t.dropped; }), all.end());
    if (all.empty()) break;
  }
  return best;
}

// The best bound within max_duration: every subset size that fits, stretched to fill it.
Trial search_within(const Layout& L, const PlanOptions& o, const std::vector<int>& order, PlanResult* res) {
  const std::vector<Trial> all = candidates(L, o, order);
  Trial best;
  bool have = false;
  for (Trial t : all) {
    if (t.c.duration > o.max_duration || static_cast<int>(res->tried.size()) >= o.max_evaluations) continue;
    const double settle = t.c.groups * o.settle;
    t.stretch = std::max(1.0, (o.max_duration - settle) / (t.c.duration - settle) * 0.995);
    t = run_trial(L, o, order, t, res);
    if (t.c.duration > o.max_duration + 1e-9) continue;
    if (!have || t.excess() < best.excess()) { best = t; have = true; }
  }
  if (!have) throw InputError(strformat("max_duration: %.3g s is shorter than the shortest program (%.3g s)",
                                        o.max_duration, all.front().c.duration));
  return best;
}

Json plan_json(const PlanOptions& o, const PlanResult& r) {
  Json j{{"duration", r.chosen.duration},
         {"rms_position", r.chosen.rms_position},
         {"rms_sensing_axis", r.chosen.rms_sensing_axis},
         {"targets_met", r.chosen.targets_met},
         {"target_position", o.target_position},
         {"target_sensing_axis", o.target_axis},
         {"calibrate", to_string(o.calibration)},
         {"emitters", r.chosen.emitters},
         {"coils_per_emitter", r.chosen.coils},
         {"groups", r.chosen.groups},
         {"carrier_spacing", r.carrier_spacing},
         {"min_relative_amplitude", r.min_amplitude},
         {"settle", o.settle},
         {"noise_density", o.noise_density},
         {"ambient", o.ambient},
         {"assumed_bandwidth", o.bandwidth},
         {"sequential_duration", r.sequential_duration},
         {"rms_position_scale_known", r.rms_position_scale_known},
         {"confidence", o.confidence},
         {"rms_position_at_confidence", r.chosen.position_figure},
         {"model", "Cramer-Rao bound at the nominal layout (estimation/crb.h), Bayesian with the "
                   "tolerances when calibrating; per entry rho^2 (1 + fc/f) (1 + (f/fb)^2) / (T a^2)"}};
  j["rms_position_interval_90"] = Json::array({r.chosen.rms_position_low, r.chosen.rms_position_high});
  j["position_target_probability"] = r.chosen.position_target_probability;
  return j;
}

}  // namespace

PlanResult plan_drives(const Layout& L, const PlanOptions& o) {
  o.validate();
  PlanResult res;
  const std::vector<int> order = emitter_order(L);
  res.sequential_duration = 0.5 * (static_cast<double>(order.size()) + L.num_sources() + L.num_head_coils());
  const Trial t = o.max_duration > 0 ? search_within(L, o, order, &res) : search_fastest(L, o, order, &res);
  if (!std::isfinite(t.c.rms_position))
    throw InputError("layout: no program localizes any sensor (no receiver within the zone of an emitter, or no pair "
                     "that fixes a pose): check the positions' unit (m) and the zone");
  Program p = make_program(L, o, order, t.c.emitters, t.c.coils, t.c.groups, t.stretch);
  complete(L, o, &p);
  res.chosen = t.c;
  if (o.confidence == 0) single_run_spread(o, t.weights, &res.chosen);  // the chosen program's spread
  res.carrier_spacing = std::numeric_limits<double>::infinity();
  for (const auto& g : p.groups) {
    res.carrier_spacing = std::min(res.carrier_spacing, 1.0 / g.window);
    for (double a : g.amplitude) res.min_amplitude = std::min(res.min_amplitude, a);
  }
  if (!t.c.targets_met)
    res.warnings.push_back(strformat("targets not met: the best program found predicts %.1f um%s and %.3f deg",
                                     t.c.position_figure * 1e6,
                                     o.confidence > 0 ? " (one acquisition, at the confidence)" : "",
                                     t.c.rms_sensing_axis * 180 / kPi));
  if (o.calibration != CalibrationLevel::kNone) res.rms_position_scale_known = position_bound_with_scale_known(L, o, p);
  res.schedule = to_schedule(L, o, p);
  res.schedule.plan = plan_json(o, res);
  return res;
}

}  // namespace opmloc
