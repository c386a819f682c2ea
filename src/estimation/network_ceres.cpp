// opmloc/estimation/network_ceres.cpp — the NetworkProblem as a Ceres problem: the
// pose and head-coil manifolds, one cost per edge and per prior, the stop rule, the solve
// and the Jacobian-based information that tests check information() against.
#include "estimation/network_problem.h"

#include <ceres/ceres.h>
#include <Eigen/Geometry>

#include <array>

#include "physics/rotation.h"
#include "math/stage_timer.h"

namespace opmloc {

namespace {

constexpr int kPoseAmbient = 7;  // p (3), unit quaternion (x, y, z, w: Eigen's storage)
constexpr int kHeadAmbient = 6;  // p (3), unit axis (3)

Eigen::Quaterniond quaternion_exp(const Vec3d& w) {
  const double a = w.norm();
  if (a < 1e-12) return Eigen::Quaterniond(1.0, 0.5 * w(0), 0.5 * w(1), 0.5 * w(2)).normalized();
  return Eigen::Quaterniond(Eigen::AngleAxisd(a, w / a));
}

Pose pose_of(const double* x) {
  Pose p;
  p.position = Vec3d(x[0], x[1], x[2]);
  p.R = Eigen::Map<const Eigen::Quaterniond>(x + 3).toRotationMatrix();
  return p;
}

std::array<double, kPoseAmbient> pose_params(const Pose& p) {
  const Eigen::Quaterniond q(p.R);
  return {p.position(0), p.position(1), p.position(2), q.x(), q.y(), q.z(), q.w()};
}

// The "lifting" manifolds: the cost functions return Jacobians with respect to the
// tangent (left perturbation at the current value) in the first tangent-size columns of
// their ambient Jacobian and zeros in the rest, so the plus Jacobian is [I; 0].
void identity_lift(int ambient, int tangent, double* J) {
  for (int r = 0; r < ambient; ++r)
    for (int c = 0; c < tangent; ++c) J[r * tangent + c] = r == c ? 1.0 : 0.0;
}

class PoseManifold : public ceres::Manifold {
 public:
  int AmbientSize() const override { return kPoseAmbient; }
  int TangentSize() const override { return 6; }
  bool Plus(const double* x, const double* d, double* out) const override {
    for (int k = 0; k < 3; ++k) out[k] = x[k] + d[k];
    const Eigen::Quaterniond q = quaternion_exp(Vec3d(d[3], d[4], d[5])) * Eigen::Map<const Eigen::Quaterniond>(x + 3);
    Eigen::Map<Eigen::Quaterniond>(out + 3) = q.normalized();
    return true;
  }
  bool PlusJacobian(const double*, double* J) const override {
    identity_lift(kPoseAmbient, 6, J);
    return true;
  }
  bool Minus(const double* y, const double* x, double* d) const override {
    for (int k = 0; k < 3; ++k) d[k] = y[k] - x[k];
    const Mat3d Ry = Eigen::Map<const Eigen::Quaterniond>(y + 3).toRotationMatrix();
    const Mat3d Rx = Eigen::Map<const Eigen::Quaterniond>(x + 3).toRotationMatrix();
    const Vec3d w = log_so3(Ry * Rx.transpose());
    for (int k = 0; k < 3; ++k) d[3 + k] = w(k);
    return true;
  }
  bool MinusJacobian(const double*, double* J) const override {
    for (int r = 0; r < 6; ++r)
      for (int c = 0; c < kPoseAmbient; ++c) J[r * kPoseAmbient + c] = r == c ? 1.0 : 0.0;
    return true;
  }
};

class HeadCoilManifold : public ceres::Manifold {
 public:
  int AmbientSize() const override { return kHeadAmbient; }
  int TangentSize() const override { return kHeadTangent; }
  bool Plus(const double* x, const double* d, double* out) const override {
    for (int k = 0; k < 3; ++k) out[k] = x[k] + d[k];
    const Vec3d a(x[3], x[4], x[5]);
    const Vec3d b = direction_exp(a, Eigen::Vector2d(d[3], d[4]));
    for (int k = 0; k < 3; ++k) out[3 + k] = b(k);
    return true;
  }
  bool PlusJacobian(const double*, double* J) const override {
    identity_lift(kHeadAmbient, kHeadTangent, J);
    return true;
  }
  bool Minus(const double* y, const double* x, double* d) const override {
    for (int k = 0; k < 3; ++k) d[k] = y[k] - x[k];
    const Eigen::Vector2d t = direction_log(Vec3d(x[3], x[4], x[5]), Vec3d(y[3], y[4], y[5]));
    d[3] = t(0);
    d[4] = t(1);
    return true;
  }
  bool MinusJacobian(const double*, double* J) const override {
    for (int r = 0; r < kHeadTangent; ++r)
      for (int c = 0; c < kHeadAmbient; ++c) J[r * kHeadAmbient + c] = r == c ? 1.0 : 0.0;
    return true;
  }
};

// Parameter storage of one solve.
struct Params {
  std::vector<std::array<double, kPoseAmbient>> pose;
  std::vector<Eigen::VectorXd> calib;
  std::vector<std::array<double, kHeadAmbient>> head;
  std::vector<double> head_moment;
};

// One edge: blocks [source geometry?] [receiver pose] [source calibration?] [receiver calibration?].
class EdgeCost : public ceres::CostFunction {
 public:
  EdgeCost(const Layout& L, const Edge& e, FieldModel model, bool src_geom, bool src_calib,
           bool rcv_calib, int chain_size, bool rcv_curvature, const NetworkState& x)
      : L_(L), e_(e), model_(model), src_geom_(src_geom), src_calib_(src_calib), rcv_calib_(rcv_calib),
        chain_size_(chain_size), rcv_curvature_(rcv_curvature) {
    set_num_residuals(e.residuals());
    auto* sizes = mutable_parameter_block_sizes();
    if (src_geom) sizes->push_back(e.source.is_head_coil() ? kHeadAmbient : kPoseAmbient);
    sizes->push_back(kPoseAmbient);
    if (src_calib) sizes->push_back(e.source.is_head_coil() ? 1 : static_cast<int>(x.calib[e.source.index].size()));
    if (rcv_calib) sizes->push_back(static_cast<int>(x.calib[e.receiver.value].size()));
    if (chain_size > 0) sizes->push_back(chain_size);
    if (rcv_curvature) sizes->push_back(1);
    // Values of the ends that are not parameters here (held or fixed).
    const_ = edge_ends(L, x, e);
    const_chain_ = x.chain;
    const_rcv_curvature_ = x.receiver_curvature.size() > 0 ? x.receiver_curvature[e.receiver.value] : 0.0;
    if (e.source.is_sensor()) const_src_calib_ = x.calib[e.source.index];
    const_rcv_calib_ = x.calib[e.receiver.value];
    if (e.source.is_head_coil()) {
      const_head_axis_ = x.head[e.source.index].axis;
      const_head_moment_ = x.head[e.source.index].moment_error;
    }
  }

  bool Evaluate(double const* const* x, double* residuals, double** jac) const override {
    int k = 0;
    EdgeEnds ends = const_;
    Vec3d head_axis = const_head_axis_;
    double head_moment = const_head_moment_;
    const int geom_block = src_geom_ ? k : -1;
    if (src_geom_) {
      if (e_.source.is_head_coil()) {
        ends.src = Pose{Vec3d(x[k][0], x[k][1], x[k][2]), Mat3d::Identity()};
        head_axis = Vec3d(x[k][3], x[k][4], x[k][5]);
      } else {
        ends.src = pose_of(x[k]);
      }
      ++k;
    }
    const int rcv_block = k++;
    ends.rcv = pose_of(x[rcv_block]);
    const int src_calib_block = src_calib_ ? k++ : -1;
    const int rcv_calib_block = rcv_calib_ ? k++ : -1;
    const int chain_block = chain_size_ > 0 ? k++ : -1;
    const int curv_block = rcv_curvature_ ? k++ : -1;
    const Element& src = L_.element(e_.source);
    if (e_.source.is_sensor()) {
      ends.src_calib = src_calib_ ? x[src_calib_block] : const_src_calib_.data();
      ends.coils = sensor_coils(src, ends.src_calib);
    } else if (e_.source.is_head_coil()) {
      if (src_calib_) head_moment = x[src_calib_block][0];
      ends.coils = head_coil_view(src, head_axis, head_moment);
    }
    ends.rcv_calib = rcv_calib_ ? x[rcv_calib_block] : const_rcv_calib_.data();
    ends.axes = sensor_axes(L_.sensor(e_.receiver), ends.rcv_calib);
    apply_chain(e_, chain_block >= 0 ? x[chain_block] : (const_chain_.size() ? const_chain_.data() : nullptr),
                curv_block >= 0 ? x[curv_block] : &const_rcv_curvature_, &ends);
    const EdgeJacobians which = !jac ? EdgeJacobians::kNone
                                : (src_calib_ || rcv_calib_ || chain_block >= 0 || curv_block >= 0) ? EdgeJacobians::kAll
                                                                                                    : EdgeJacobians::kPoses;
    // Scratch of the calling thread (~8 kB): one per cost would be 140 MB on 128 sensors,
    // faulted in page by page while the problem is built.
    thread_local EdgeLinearization lin_;
    linearize_edge(L_, e_, ends, model_, which, &lin_);
    const int R = e_.residuals();
    for (int a = 0; a < R; ++a) residuals[a] = lin_.residual(a);
    if (!jac) return true;
    if (geom_block >= 0) write(jac[geom_block], lin_.J_src_geom, parameter_block_sizes()[geom_block]);
    write(jac[rcv_block], lin_.J_rcv_pose, kPoseAmbient);
    if (src_calib_block >= 0) write(jac[src_calib_block], lin_.J_src_calib, parameter_block_sizes()[src_calib_block]);
    if (rcv_calib_block >= 0) write(jac[rcv_calib_block], lin_.J_rcv_calib, parameter_block_sizes()[rcv_calib_block]);
    if (chain_block >= 0 && jac[chain_block]) {
      double* J = jac[chain_block];
      std::fill(J, J + R * chain_size_, 0.0);
      for (int a = 0; a < R; ++a) J[a] = lin_.J_chain(a, 0);
    }
    if (curv_block >= 0 && jac[curv_block])
      for (int a = 0; a < R; ++a) jac[curv_block][a] = lin_.J_rcv_curvature(a, 0);
    return true;
  }

 private:
  // Row-major residuals x ambient; columns beyond the tangent are zero (lifting).
  static void write(double* dst, const BlockJacobian& J, int ambient) {
    if (!dst) return;
    const int R = static_cast<int>(J.rows()), T = static_cast<int>(J.cols());
    for (int a = 0; a < R; ++a)
      for (int c = 0; c < ambient; ++c) dst[a * ambient + c] = c < T ? J(a, c) : 0.0;
  }
  const Layout& L_;
  const Edge& e_;
  FieldModel model_;
  bool src_geom_, src_calib_, rcv_calib_;
  int chain_size_;
  bool rcv_curvature_;
  EdgeEnds const_;
  Eigen::VectorXd const_chain_;
  double const_rcv_curvature_ = 0.0;
  Eigen::VectorXd const_src_calib_, const_rcv_calib_;
  Vec3d const_head_axis_ = Vec3d::UnitZ();
  double const_head_moment_ = 0.0;
};

// Independent Gaussian priors at zero: r_k = x_k / sigma_k (sigma 0: held, no residual weight).
class ZeroPriorCost : public ceres::CostFunction {
 public:
  explicit ZeroPriorCost(std::vector<double> sigma) : w_(sigma.size()) {
    for (size_t k = 0; k < sigma.size(); ++k) w_[k] = sigma[k] > 0 ? 1.0 / sigma[k] : 0.0;
    set_num_residuals(static_cast<int>(w_.size()));
    mutable_parameter_block_sizes()->push_back(static_cast<int>(w_.size()));
  }
  bool Evaluate(double const* const* x, double* r, double** jac) const override {
    const int n = static_cast<int>(w_.size());
    for (int k = 0; k < n; ++k) r[k] = w_[k] * x[0][k];
    if (jac && jac[0])
      for (int a = 0; a < n; ++a)
        for (int c = 0; c < n; ++c) jac[0][a * n + c] = a == c ? w_[a] : 0.0;
    return true;
  }

 private:
  std::vector<double> w_;
};

// (|p_a - p_b| - d) / sigma on two pose blocks.
class DistanceCost : public ceres::SizedCostFunction<1, kPoseAmbient, kPoseAmbient> {
 public:
  explicit DistanceCost(DistancePrior p) : p_(p) {}
  bool Evaluate(double const* const* x, double* r, double** jac) const override {
    const Vec3d d(x[0][0] - x[1][0], x[0][1] - x[1][1], x[0][2] - x[1][2]);
    const double len = d.norm();
    r[0] = (len - p_.distance) / p_.sigma;
    const Vec3d u = len > 0 ? Vec3d(d / len) : Vec3d::Zero();
    for (int b = 0; b < 2 && jac; ++b) {
      if (!jac[b]) continue;
      for (int c = 0; c < kPoseAmbient; ++c) jac[b][c] = c < 3 ? (b == 0 ? 1.0 : -1.0) * u(c) / p_.sigma : 0.0;
    }
    return true;
  }

 private:
  DistancePrior p_;
};

class ProgressCallback : public ceres::IterationCallback {
 public:
  explicit ProgressCallback(std::function<void(int, double)> fn) : fn_(std::move(fn)) {}
  ceres::CallbackReturnType operator()(const ceres::IterationSummary& s) override {
    if (fn_) fn_(s.iteration, s.cost);
    return ceres::SOLVER_CONTINUE;
  }

 private:
  std::function<void(int, double)> fn_;
};

// Near Gauss-Newton from the start (see solver_options).
constexpr double kInitialTrustRegionRadius = 1e10;
// A cost change below which a Gauss-Newton step is statistically nothing: the costs are
// 1/2 chi2 of whitened residuals, and near the optimum a step's decrease is 1/2 its
// squared Mahalanobis length, so 1e-4 is a step of 0.014 sigma in the information's norm
// (the next one, Gauss-Newton converging quadratically, far less).
constexpr double kNegligibleCostChange = 1e-4;

// Ends the solve after a successful undamped step whose decrease is negligible
// (kNegligibleCostChange): Ceres' relative function tolerance would spend one more
// factorization to find a change of 1e-15 (on 128 sensors calibrated: 0.5 s a step).
// "Undamped": the trust region never shrank below its start, so the step was the
// Gauss-Newton one and not a crawl along a damped direction far from the optimum.
// Not predicted from the steps' decay: with gains calibrated the steps can converge
// linearly (rate 0.05-0.1 along the prior-determined scale), and a quadratic
// extrapolation then stops 0.13 sigma short (NetworkProblem.StatisticalStop...).
// With a hand-over threshold (SolveOptions) it also ends after an undamped step whose
// decrease is below it and at most kHandOverRatio of the step before (converging
// superlinearly): the caller then finishes with refine(), which decides convergence by
// the same 1e-4 on the predicted decrease, without one more factorization.
class StatisticalConvergence : public ceres::IterationCallback {
 public:
  explicit StatisticalConvergence(double hand_over) : hand_over_(hand_over) {}
  ceres::CallbackReturnType operator()(const ceres::IterationSummary& s) override {
    constexpr double kHandOverRatio = 0.05;
    if (s.iteration == 0 || !s.step_is_successful) return ceres::SOLVER_CONTINUE;
    const bool undamped = s.trust_region_radius >= kInitialTrustRegionRadius && s.cost_change >= 0;
    const double previous = previous_change_;
    previous_change_ = s.cost_change;
    if (undamped && s.cost_change < kNegligibleCostChange) return ceres::SOLVER_TERMINATE_SUCCESSFULLY;
    if (undamped && hand_over_ > 0 && s.cost_change < hand_over_ && s.cost_change <= kHandOverRatio * previous) {
      handed_over = true;
      return ceres::SOLVER_TERMINATE_SUCCESSFULLY;
    }
    return ceres::SOLVER_CONTINUE;
  }
  bool handed_over = false;

 private:
  double hand_over_;
  double previous_change_ = 0;
};

bool any_free(const std::vector<int>& v) {
  for (int k : v)
    if (k >= 0) return true;
  return false;
}

}  // namespace
struct NetworkProblem::SolveBlocks {
  explicit SolveBlocks(const ceres::Problem::Options& o) : problem(o) {}
  // (declared before the problem: destroyed after it)
  Params p;
  Eigen::VectorXd chain, rcurv;
  std::vector<bool> calib_free;
  PoseManifold pose_manifold;
  HeadCoilManifold head_manifold;
  std::vector<std::unique_ptr<ceres::Manifold>> subset_manifolds;
  int residual_blocks = 0;
  ceres::Problem problem;
  /// Where a block's values live for Ceres.
  double* storage(const ParameterBlock& blk) {
    switch (blk.kind) {
      case BlockKind::kPose: return p.pose[blk.owner].data();
      case BlockKind::kCalibration: return p.calib[blk.owner].data();
      case BlockKind::kHeadCoil: return p.head[blk.owner].data();
      case BlockKind::kHeadMoment: return &p.head_moment[blk.owner];
      case BlockKind::kChainCurvature: return chain.data();
      case BlockKind::kReceiverCurvature: return &rcurv[blk.owner];
    }
    return nullptr;
  }
};

namespace {

ceres::Problem::Options problem_options() {
  ceres::Problem::Options popt;
  popt.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  popt.disable_all_safety_checks = true;  // the blocks are built right here
  return popt;
}

ceres::Solver::Options solver_options(const SolveOptions& so) {
  ceres::Solver::Options o;
  o.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  o.max_num_iterations = std::max(0, so.max_iterations);
  o.num_threads = std::max(1, so.num_threads);
  o.function_tolerance = 1e-11;
  o.gradient_tolerance = 1e-14;
  o.parameter_tolerance = 1e-12;
  // Near Gauss-Newton from the start: the problem is nearly quadratic from a patent-method
  // start, and its prior-determined modes (the global scale of a calibration, the body
  // frames against the axis tilts) have a small curvature that a small initial trust
  // region would crawl along.
  o.initial_trust_region_radius = kInitialTrustRegionRadius;
  o.logging_type = ceres::SILENT;
  if (const char* r = std::getenv("OPMLOC_CERES_REPORT"); r && std::string(r) == "2") {
    o.logging_type = ceres::PER_MINIMIZER_ITERATION;  // every iteration on stdout
    o.minimizer_progress_to_stdout = true;
  }
  return o;
}

Params params_of(const NetworkState& x) {
  Params p;
  for (const Pose& pose : x.pose) p.pose.push_back(pose_params(pose));
  p.calib = x.calib;
  for (const HeadCoilState& s : x.head) {
    p.head.push_back({s.position(0), s.position(1), s.position(2), s.axis(0), s.axis(1), s.axis(2)});
    p.head_moment.push_back(s.moment_error);
  }
  return p;
}

void store(const Params& p, NetworkState* x) {
  for (size_t i = 0; i < x->pose.size(); ++i) x->pose[i] = pose_of(p.pose[i].data());
  x->calib = p.calib;
  for (size_t h = 0; h < x->head.size(); ++h) {
    x->head[h].position = Vec3d(p.head[h][0], p.head[h][1], p.head[h][2]);
    x->head[h].axis = Vec3d(p.head[h][3], p.head[h][4], p.head[h][5]).normalized();
    x->head[h].moment_error = p.head_moment[h];
  }
}

}  // namespace

// One residual block per used edge: [source geometry?] [receiver pose] [source calibration?]
// [receiver calibration?] [chain curvature?] [receiver curvature?].
void NetworkProblem::add_edge_costs(SolveBlocks* b, const NetworkState& x) const {
  const ParameterIndex& ix = index_;
  const int nchain = ix.num_chain();
  Params& p = b->p;
  NetworkState xc = x;  // the values of the ends that are not parameters of a cost
  xc.chain = b->chain;
  xc.receiver_curvature = b->rcurv;
  for (const Edge& e : G_.edges()) {
    if (!uses(e)) continue;
    const bool head = e.source.is_head_coil();
    const bool src_geom = e.source.is_sensor() || (head && ix.head(e.source.head_coil()) >= 0);
    const bool src_calib = (e.source.is_sensor() && b->calib_free[e.source.index]) ||
                           (head && ix.head_moment(e.source.head_coil()) >= 0);
    const bool rcv_calib = b->calib_free[e.receiver.value];
    std::vector<double*> blocks;
    if (src_geom) blocks.push_back(head ? p.head[e.source.index].data() : p.pose[e.source.index].data());
    blocks.push_back(p.pose[e.receiver.value].data());
    if (src_calib) blocks.push_back(head ? &p.head_moment[e.source.index] : p.calib[e.source.index].data());
    if (rcv_calib) blocks.push_back(p.calib[e.receiver.value].data());
    const bool use_chain = nchain > 0 && (e.frequency[0] > 0 || e.frequency[1] > 0 || e.frequency[2] > 0);
    if (use_chain) blocks.push_back(b->chain.data());
    const bool use_curv = use_chain && ix.receiver_curvature(e.receiver) >= 0;
    if (use_curv) blocks.push_back(&b->rcurv[e.receiver.value]);
    ceres::LossFunction* loss = make_ceres_loss(opt_.loss, e.residuals());  // the problem owns it
    b->problem.AddResidualBlock(
        new EdgeCost(L_, e, opt_.model, src_geom, src_calib, rcv_calib, use_chain ? nchain : 0, use_curv, xc), loss, blocks);
    ++b->residual_blocks;
  }
}

// Every block of the table that an edge uses: its manifold (poses, head coils,
// calibrations with held components) and its prior as a residual block; the gauge (held
// poses constant) and the distance priors.
void NetworkProblem::add_manifolds_and_priors(SolveBlocks* b) const {
  ceres::Problem& problem = b->problem;
  for (const ParameterBlock& blk : index_.blocks()) {
    double* x = b->storage(blk);
    if (!problem.HasParameterBlock(x)) continue;
    if (blk.kind == BlockKind::kPose) problem.SetManifold(x, &b->pose_manifold);
    if (blk.kind == BlockKind::kHeadCoil) problem.SetManifold(x, &b->head_manifold);
    if (blk.kind == BlockKind::kCalibration && blk.free() < static_cast<int>(blk.components.size())) {
      std::vector<int> held;
      for (size_t k = 0; k < blk.components.size(); ++k)
        if (blk.components[k] < 0) held.push_back(static_cast<int>(k));
      b->subset_manifolds.push_back(std::make_unique<ceres::SubsetManifold>(static_cast<int>(blk.components.size()), held));
      problem.SetManifold(x, b->subset_manifolds.back().get());
    }
    bool prior = false;
    for (double sigma : blk.prior) prior = prior || sigma > 0;
    if (prior) problem.AddResidualBlock(new ZeroPriorCost(blk.prior), nullptr, x);
  }
  for (int i = 0; i < L_.num_sensors(); ++i) {  // the held pose: in the problem, not a parameter
    double* x = b->p.pose[i].data();
    if (index_.pose(SensorIndex(i)) >= 0 || !problem.HasParameterBlock(x)) continue;
    problem.SetManifold(x, &b->pose_manifold);
    problem.SetParameterBlockConstant(x);
  }
  for (const DistancePrior& d : opt_.distances)
    if (problem.HasParameterBlock(b->p.pose[d.a.value].data()) && problem.HasParameterBlock(b->p.pose[d.b.value].data()))
      problem.AddResidualBlock(new DistanceCost(d), nullptr, b->p.pose[d.a.value].data(), b->p.pose[d.b.value].data());
}

void NetworkProblem::build(SolveBlocks* b, const NetworkState& x) const {
  const int N = L_.num_sensors();
  b->p = params_of(x);
  b->chain = x.chain.size() == 1 ? x.chain : Eigen::VectorXd::Zero(1);
  b->rcurv = x.receiver_curvature.size() == N ? x.receiver_curvature : Eigen::VectorXd::Zero(N);
  b->calib_free.assign(N, false);
  for (int i = 0; i < N; ++i) b->calib_free[i] = active(SensorIndex(i)) && any_free(index_.calib_components(SensorIndex(i)));
  add_edge_costs(b, x);
  if (b->residual_blocks > 0) add_manifolds_and_priors(b);
}

Eigen::MatrixXd NetworkProblem::ceres_information(const NetworkState& x) const {
  SolveBlocks b(problem_options());
  build(&b, x);
  // The table is in offset order, each block's free components contiguous in component
  // order: the tangent columns of Problem::Evaluate over its blocks are ParameterIndex's.
  ceres::Problem::EvaluateOptions eo;
  for (const ParameterBlock& blk : index_.blocks())
    if (b.problem.HasParameterBlock(b.storage(blk))) eo.parameter_blocks.push_back(b.storage(blk));
  eo.apply_loss_function = true;
  ceres::CRSMatrix J;
  b.problem.Evaluate(eo, nullptr, nullptr, nullptr, &J);
  Eigen::MatrixXd Jd = Eigen::MatrixXd::Zero(J.num_rows, J.num_cols);
  for (int r = 0; r < J.num_rows; ++r)
    for (int k = J.rows[r]; k < J.rows[r + 1]; ++k) Jd(r, J.cols[k]) = J.values[k];
  return Jd.transpose() * Jd;
}

SolveReport NetworkProblem::solve(NetworkState* x, const SolveOptions& so) const {
  so.validate();
  StageTimer tb("problem: build + solve");
  SolveBlocks b(problem_options());
  build(&b, *x);
  if (b.residual_blocks == 0) return SolveReport{"no measurement", false, 0, 0, 0};

  ceres::Solver::Options o = solver_options(so);
  ProgressCallback cb(so.progress);
  if (so.progress) o.callbacks.push_back(&cb);
  StatisticalConvergence converged(so.hand_over_cost_change);
  if (so.statistical_stop) o.callbacks.push_back(&converged);
  ceres::Solver::Summary sum;
  {
    StageTimer t("problem: ceres::Solve");
    ceres::Solve(o, &b.problem, &sum);
  }
  if (std::getenv("OPMLOC_CERES_REPORT")) std::fprintf(stderr, "%s\n", sum.FullReport().c_str());

  store(b.p, x);
  x->chain = b.chain;
  x->receiver_curvature = b.rcurv;
  SolveReport r;
  r.handed_over = sum.termination_type == ceres::USER_SUCCESS && converged.handed_over;
  r.termination = r.handed_over ? "HANDED_OVER: converging superlinearly; refine() finishes"
                  : sum.termination_type == ceres::USER_SUCCESS
                      ? "CONVERGENCE: a Gauss-Newton step changed the cost by less than 1e-4 (negligible in chi2)"
                      : std::string(ceres::TerminationTypeToString(sum.termination_type)) + ": " + sum.message;
  r.usable = sum.IsSolutionUsable() && std::isfinite(sum.final_cost);
  r.initial_cost = sum.initial_cost;
  r.final_cost = sum.final_cost;
  r.iterations = std::max(0, static_cast<int>(sum.iterations.size()) - 1);
  return r;
}

// Gauss-Newton steps with a fixed inverse: the gradient of the Ceres cost that solve()
// minimises (loss, priors and distances included), in ParameterIndex order, and the
// step -F^-1 g through the same manifolds.
RefineReport NetworkProblem::refine(NetworkState* x, const NewtonSolve& newton, int max_steps, int num_threads) const {
  StageTimer t("problem: refine");
  RefineReport r;
  SolveBlocks b(problem_options());
  build(&b, *x);
  if (b.residual_blocks == 0) return r;
  ceres::Problem::EvaluateOptions eo;
  for (const ParameterBlock& blk : index_.blocks())
    if (b.problem.HasParameterBlock(b.storage(blk))) eo.parameter_blocks.push_back(b.storage(blk));
  eo.apply_loss_function = true;
  eo.num_threads = std::max(1, num_threads);
  double cost = 0;
  std::vector<double> g;
  b.problem.Evaluate(eo, &cost, nullptr, &g, nullptr);
  r.cost_before = r.cost_after = cost;
  for (int step = 0; step <= max_steps; ++step) {
    if (static_cast<int>(g.size()) != index_.dimension()) return r;
    const Eigen::Map<const Eigen::VectorXd> gv(g.data(), static_cast<Eigen::Index>(g.size()));
    const Eigen::VectorXd d = -newton(gv);
    r.predicted_decrease = -0.5 * gv.dot(d);
    if (!std::isfinite(r.predicted_decrease) || r.predicted_decrease < 0) break;
    if (r.predicted_decrease < kNegligibleCostChange) {
      r.converged = true;
      break;
    }
    if (step == max_steps) break;
    const Params before = b.p;
    const Eigen::VectorXd chain_before = b.chain, rcurv_before = b.rcurv;
    double next = 0;
    const bool applied = apply_tangent_step(&b, eo.parameter_blocks, d);
    if (applied) b.problem.Evaluate(eo, &next, nullptr, &g, nullptr);
    if (!applied || !(next <= cost + kNegligibleCostChange)) {
      // The fixed inverse no longer fits here: this step undone, the ones before kept
      // (not converged; the caller inverts again or lets Ceres finish).
      b.p = before;
      b.chain = chain_before;
      b.rcurv = rcurv_before;
      break;
    }
    cost = r.cost_after = next;
    ++r.steps;
  }
  store(b.p, x);
  x->chain = b.chain;
  x->receiver_curvature = b.rcurv;
  return r;
}

bool NetworkProblem::apply_tangent_step(SolveBlocks* b, const std::vector<double*>& blocks, const Eigen::VectorXd& d) const {
  int offset = 0;
  std::vector<double> moved;
  for (double* x : blocks) {
    const int ambient = b->problem.ParameterBlockSize(x), tangent = b->problem.ParameterBlockTangentSize(x);
    if (offset + tangent > d.size()) return false;
    if (const ceres::Manifold* m = b->problem.GetManifold(x)) {
      moved.assign(ambient, 0.0);
      if (!m->Plus(x, d.data() + offset, moved.data())) return false;
      std::copy(moved.begin(), moved.end(), x);
    } else {
      for (int k = 0; k < ambient; ++k) x[k] += d(offset + k);
    }
    offset += tangent;
  }
  return offset == d.size();
}

}  // namespace opmloc
