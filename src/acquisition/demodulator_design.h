// opmloc/acquisition/demodulator_design.h — inside the demodulator (not a public header):
// one span's least-squares design (rows kept after the settling, the carrier, nuisance,
// drift and line columns, X^T X factorised once for every channel) and one channel's fit.
#pragma once

#include <vector>

#include <Eigen/Dense>

#include "acquisition/demodulator.h"

namespace opmloc {

struct Demodulator::Design {
  long a = 0, b = 0;
  std::vector<long> rows;       // kept sample indices
  int p = 0;
  std::vector<int> col0, m;     // per target: first column, coils (I at col0 + j, Q at col0 + m + j)
  std::vector<std::vector<double>> freq;  // per target, per coil
  Eigen::MatrixXd X, XtX, XtXinv;
  Eigen::LDLT<Eigen::MatrixXd> ldlt;
  // Sidebands (identification pass): columns, their products with X, expectations.
  Eigen::MatrixXd Xs, XstX;
  Eigen::VectorXd expect;
  std::vector<double> side_target;  // per sideband column: the carrier it measures
  std::vector<double> side_freq;    // per sideband column: its own frequency (Hz)
  std::vector<const Drive*> others;  // drives of other spans active in [a, b): nuisance columns
  int others_col0 = 0, base = 0;     // first column of the others, of the drift polynomial
  bool ok = false;
};

// The least-squares fit of one receiver channel. cinv: the channel's own (X^T X)^-1 when
// samples were excluded, else the design's.
struct Demodulator::ChannelFit {
  Eigen::VectorXd beta;
  Eigen::MatrixXd own;
  const Eigen::MatrixXd* cinv = nullptr;
  double s2 = 0;
  bool ok = false;
};

}  // namespace opmloc
