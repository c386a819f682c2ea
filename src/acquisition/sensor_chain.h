// opmloc/acquisition/sensor_chain.h — a simulated sensor's chain: its noise (white
// and 1/f) and its first-order low-pass response.
// Internal to the recording simulator (recording_simulator.cpp); not a public API.
#pragma once

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "physics/rotation.h"

namespace opmloc {

// 1/f noise: a bank of AR(1) processes whose Lorentzians sum to rho^2 fc / f, plus white.
class SensorNoise {
 public:
  SensorNoise(double rho, double fc, double fs, int channels, std::mt19937_64& rng) : white_(rho * std::sqrt(fs / 2.0)) {
    std::normal_distribution<double> g;
    if (fc > 0) {
      std::vector<double> fk;
      for (double f = 0.01; f < std::min(200.0, fs / 4); f *= std::sqrt(10.0)) fk.push_back(f);
      double S = 0;
      for (double f : fk) S += 1.0 / (f * (1.0 + (fc / f) * (fc / f)));
      const double c = rho * rho / S;  // S(fc) = rho^2
      for (double f : fk) {
        const double a = std::exp(-2.0 * kPi * f / fs);
        alpha_.push_back(a);
        beta_.push_back((1.0 - a) * std::sqrt((c / f) * fs / 2.0));
      }
    }
    const size_t P = alpha_.size();
    state_.resize(static_cast<size_t>(channels) * P);
    for (int ch = 0; ch < channels; ++ch)
      for (size_t k = 0; k < P; ++k)
        state_[ch * P + k] = g(rng) * beta_[k] / std::sqrt(1.0 - alpha_[k] * alpha_[k]);
  }
  double next(int ch, std::mt19937_64& rng) {
    double noise = white_ * g_(rng);
    const size_t P = alpha_.size();
    for (size_t k = 0; k < P; ++k) {
      double& st = state_[ch * P + k];
      st = alpha_[k] * st + beta_[k] * g_(rng);
      noise += st;
    }
    return noise;
  }

 private:
  double white_;
  std::vector<double> alpha_, beta_, state_;
  std::normal_distribution<double> g_;
};

// First-order low-pass, bilinear transform prewarped at the cut-off; fc 0: flat.
struct LowPass {
  double k = 0;  // 1 / tan(pi fc / fs)
  double x1 = 0, y1 = 0;
  bool primed = false;
  double step(double x) {
    if (k == 0) return x;
    if (!primed) {  // start in the steady state of the first input
      x1 = y1 = x;
      primed = true;
    }
    const double y = (x + x1 - (1.0 - k) * y1) / (1.0 + k);
    x1 = x;
    y1 = y;
    return y;
  }
};

}  // namespace opmloc
