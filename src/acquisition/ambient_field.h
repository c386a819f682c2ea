// opmloc/acquisition/ambient_field.h — the ambient field of a simulated acquisition.
// Internal to the recording simulator (recording_simulator.cpp); not a public API.
#pragma once

#include <cmath>
#include <random>
#include <vector>

#include "acquisition/recording_simulator.h"
#include "physics/rotation.h"

namespace opmloc {

// Ambient field: slow uniform drift and drifting gradient, line frequency and harmonics
// with gradients, a static offset per channel.

inline Mat3d random_traceless_symmetric(std::mt19937_64& rng, double scale) {
  std::normal_distribution<double> g;
  Mat3d G;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) G(i, j) = g(rng);
  G = 0.5 * (G + G.transpose());
  G -= (G.trace() / 3.0) * Mat3d::Identity();
  return G * (scale / G.norm());
}

class AmbientField {
 public:
  AmbientField(const AmbientModel& amb, const Layout& L, int channels, std::mt19937_64& rng) {
    std::normal_distribution<double> g;
    std::uniform_real_distribution<double> uphase(0.0, 2.0 * kPi);
    for (double P : {17.0, 43.0, 101.0}) {
      const Vec3d v(g(rng), g(rng), g(rng));
      const Mat3d G = random_traceless_symmetric(rng, amb.drift_gradient / std::sqrt(3.0));
      slow_.push_back({v.normalized() * (amb.drift / std::sqrt(3.0)), G, P, uphase(rng)});
    }
    const double harm[5] = {1.0, 0.3, 0.45, 0.1, 0.15};
    for (int h = 0; h < 5; ++h) {
      const Vec3d v(g(rng), g(rng), g(rng));
      const Mat3d G = random_traceless_symmetric(rng, amb.line_gradient * harm[h]);
      lines_.push_back({v.normalized() * (amb.line * harm[h]), G, amb.line_frequency * (h + 1), uphase(rng)});
    }
    offset_.resize(channels);
    for (auto& v : offset_) v = amb.static_offset * g(rng);
    centre_ = Vec3d::Zero();
    for (const auto& e : L.sensors()) centre_ += e.pose.position;
    centre_ /= std::max(1, L.num_sensors());
  }
  /// Uniform field and gradient (outer frame) at time t (s).
  void at(double t, Vec3d* B, Mat3d* G) const {
    *B = Vec3d::Zero();
    *G = Mat3d::Zero();
    for (const auto& s : slow_) {
      const double v = std::sin(2.0 * kPi * t / s.period + s.phase);
      *B += v * s.amp;
      *G += v * s.grad;
    }
    for (const auto& l : lines_) {
      const double v = std::cos(2.0 * kPi * l.freq * t + l.phase);
      *B += v * l.amp;
      *G += v * l.grad;
    }
  }
  double offset(int c) const { return offset_[c]; }
  const Vec3d& centre() const { return centre_; }

 private:
  struct Slow { Vec3d amp; Mat3d grad; double period, phase; };
  struct Line { Vec3d amp; Mat3d grad; double freq, phase; };
  std::vector<Slow> slow_;
  std::vector<Line> lines_;
  std::vector<double> offset_;
  Vec3d centre_;
};

}  // namespace opmloc
