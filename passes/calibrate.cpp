#include "passes/calibrate.h"

#include <ceres/ceres.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>

namespace loopvla {
namespace {

using Matrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

int8_t code(double w, double scale, int max_code) { return static_cast<int8_t>(std::clamp(std::lround(w / scale), -static_cast<long>(max_code), static_cast<long>(max_code))); }

// The scale of one group of row `r` (columns [c0, c0 + group)) whose clip ratio minimizes the
// group's diag(H)-weighted rounding error.
double clipped_scale(const Matrix& w, int64_t r, int64_t c0, int64_t group, int max_code, const Eigen::VectorXd& h_diag) {
  double top = 0;
  for (int64_t c = c0; c < c0 + group; ++c) top = std::max(top, std::abs(w(r, c)));
  if (top == 0) return 1.0;
  double best_scale = top / max_code, best_error = INFINITY;
  for (double ratio = 1.0; ratio > 0.74; ratio -= 0.025) {
    const double s = ratio * top / max_code;
    double error = 0;
    for (int64_t c = c0; c < c0 + group; ++c) {
      const double e = w(r, c) - code(w(r, c), s, max_code) * s;
      error += h_diag(c) * e * e;
    }
    if (error < best_error) best_error = error, best_scale = s;
  }
  return best_scale;
}

// One output row's share of ||X (W - Ŵ)^T||² as a function of its group scales s, with the codes q
// fixed: (w - ŵ) H (w - ŵ)^T = s^T A s - 2 s^T c + const, A[G,G'] = q_G^T H_GG' q_G' and
// c[G] = q_G^T (H w)_G. Whitened (A = R^T R, R^T y = c) the residuals R s - y have that squared
// norm up to the constant: K/g residuals on K/g parameters, linear, so the Jacobian is R.
class WhitenedRowError : public ceres::CostFunction {
 public:
  WhitenedRowError(Matrix r, Eigen::VectorXd y) : r_(std::move(r)), y_(std::move(y)) {
    set_num_residuals(static_cast<int>(y_.size()));
    mutable_parameter_block_sizes()->push_back(static_cast<int32_t>(y_.size()));
  }

  bool Evaluate(double const* const* parameters, double* residuals, double** jacobians) const override {
    const Eigen::Map<const Eigen::VectorXd> s(parameters[0], y_.size());
    Eigen::Map<Eigen::VectorXd>(residuals, y_.size()) = r_ * s - y_;
    if (jacobians != nullptr && jacobians[0] != nullptr) Eigen::Map<Matrix>(jacobians[0], r_.rows(), r_.cols()) = r_;
    return true;
  }

 private:
  Matrix r_;
  Eigen::VectorXd y_;
};

// The whitened least-squares terms of row `row` (codes q, original weights w).
std::pair<Matrix, Eigen::VectorXd> row_terms(const Matrix& h, const Eigen::VectorXd& hw, const int8_t* q, int64_t cols, int64_t group) {
  const int64_t groups = cols / group;
  Matrix a = Matrix::Zero(groups, groups);
  Eigen::VectorXd c = Eigen::VectorXd::Zero(groups);
  Eigen::VectorXd qv(cols);
  for (int64_t k = 0; k < cols; ++k) qv(k) = q[k];
  for (int64_t g = 0; g < groups; ++g) {
    c(g) = qv.segment(g * group, group).dot(hw.segment(g * group, group));
    for (int64_t g2 = 0; g2 < groups; ++g2) {
      a(g, g2) = qv.segment(g * group, group).transpose() * h.block(g * group, g2 * group, group, group) * qv.segment(g2 * group, group);
    }
  }
  a.diagonal().array() += 1e-12 * (a.diagonal().maxCoeff() + 1.0);  // all-zero groups stay solvable
  Eigen::LLT<Matrix> llt(a);
  Matrix r = llt.matrixU();
  Eigen::VectorXd y = r.transpose().triangularView<Eigen::Lower>().solve(c);
  return {std::move(r), std::move(y)};
}

}  // namespace

QuantCodes round_weight(const std::vector<float>& w, int64_t rows, int64_t cols, int64_t group, int max_code) {
  QuantCodes out{std::vector<int8_t>(w.size()), std::vector<float>(static_cast<size_t>(rows * (cols / group)))};
  for (int64_t r = 0; r < rows; ++r) {
    for (int64_t c0 = 0; c0 < cols; c0 += group) {
      float top = 0;
      for (int64_t c = c0; c < c0 + group; ++c) top = std::max(top, std::abs(w[static_cast<size_t>(r * cols + c)]));
      const float s = top > 0 ? top / static_cast<float>(max_code) : 1.0f;
      out.scales[static_cast<size_t>(r * (cols / group) + c0 / group)] = s;
      for (int64_t c = c0; c < c0 + group; ++c) {
        out.q[static_cast<size_t>(r * cols + c)] = static_cast<int8_t>(std::clamp(std::lround(w[static_cast<size_t>(r * cols + c)] / s), -static_cast<long>(max_code), static_cast<long>(max_code)));
      }
    }
  }
  return out;
}

QuantCodes calibrate_weight(const std::vector<float>& w_in, int64_t rows, int64_t cols, int64_t group, int max_code, const std::vector<float>& x_in,
                            int64_t samples) {
  const Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> x(x_in.data(), samples, cols);
  Matrix h = (x.cast<double>().transpose() * x.cast<double>()) / static_cast<double>(samples);
  // Damping keeps H invertible (dead inputs, fewer samples than inputs) and limits overfitting to
  // the calibration set.
  const double damp = 0.01 * h.diagonal().mean() + 1e-12;
  h.diagonal().array() += damp;
  const Matrix original = Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(w_in.data(), rows, cols).cast<double>();
  const Eigen::VectorXd h_diag = h.diagonal();

  // 2. GPTQ: U upper with H^-1 = U^T U.
  const Matrix h_inverse = h.llt().solve(Matrix::Identity(cols, cols));
  const Matrix u = h_inverse.llt().matrixU();
  Matrix w = original;
  QuantCodes out{std::vector<int8_t>(w_in.size()), std::vector<float>(static_cast<size_t>(rows * (cols / group)))};
  std::vector<double> scales(out.scales.size());
  for (int64_t c0 = 0; c0 < cols; c0 += group) {
    for (int64_t r = 0; r < rows; ++r) scales[static_cast<size_t>(r * (cols / group) + c0 / group)] = clipped_scale(w, r, c0, group, max_code, h_diag);
    for (int64_t c = c0; c < c0 + group; ++c) {
      Eigen::VectorXd error(rows);
      for (int64_t r = 0; r < rows; ++r) {
        const double s = scales[static_cast<size_t>(r * (cols / group) + c0 / group)];
        const int8_t q = code(w(r, c), s, max_code);
        out.q[static_cast<size_t>(r * cols + c)] = q;
        error(r) = (w(r, c) - q * s) / u(c, c);
      }
      if (c + 1 < cols) w.rightCols(cols - c - 1).noalias() -= error * u.row(c).tail(cols - c - 1);
    }
  }

  // 3. Scales refit against the original weights, codes fixed: one residual block and one
  // parameter block per row, so the normal equations are block diagonal (sparse).
  ceres::Problem problem;
  for (int64_t r = 0; r < rows; ++r) {
    const Eigen::VectorXd hw = h * original.row(r).transpose();
    auto [rr, y] = row_terms(h, hw, out.q.data() + r * cols, cols, group);
    problem.AddResidualBlock(new WhitenedRowError(std::move(rr), std::move(y)), nullptr, scales.data() + r * (cols / group));
  }
  ceres::Solver::Options options;
  options.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  options.sparse_linear_algebra_library_type = ceres::SUITE_SPARSE;
  options.max_num_iterations = 5;
  options.num_threads = 2;
  options.logging_type = ceres::SILENT;
  ceres::Solver::Summary summary;
  ceres::Solve(options, &problem, &summary);
  for (size_t i = 0; i < scales.size(); ++i) out.scales[i] = static_cast<float>(scales[i]);
  return out;
}

}  // namespace loopvla
