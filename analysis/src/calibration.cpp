#include "hilbench/analysis/calibration.hpp"

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <numeric>
#include <thread>
#include <unsupported/Eigen/NonLinearOptimization>

namespace hilbench::analysis {

using Eigen::Matrix3d;
using Eigen::MatrixXd;
using Eigen::Vector3d;
using Eigen::VectorXd;

namespace {

constexpr double kDeg = 57.29577951308232;

void check_input(std::span<const Vector3d> m, size_t min_samples, const char* method) {
  if (m.size() < min_samples)
    throw CalibrationError(std::string(method) + ": " + std::to_string(m.size()) +
                           " samples, at least " + std::to_string(min_samples) + " are needed");
  // One vectorised test of all 3n numbers (Vector3d is 3 packed doubles); only when it fails is
  // the first sample that is not finite looked for.
  if (!Eigen::Map<const Eigen::ArrayXd>(m.front().data(), 3 * static_cast<Eigen::Index>(m.size()))
           .allFinite())
    for (size_t i = 0; i < m.size(); ++i)
      if (!m[i].allFinite())
        throw CalibrationError(std::string(method) + ": sample " + std::to_string(i) +
                               " is not finite");
  // All samples in a plane (or on a line) leave the quadric undetermined. An even subsample of at
  // most 100k samples decides that as well as all of them.
  const size_t stride = std::max<size_t>(1, m.size() / 100000);
  Vector3d mean = Vector3d::Zero();
  size_t k = 0;
  for (size_t i = 0; i < m.size(); i += stride, ++k) mean += m[i];
  mean /= static_cast<double>(k);
  Matrix3d cov = Matrix3d::Zero();
  for (size_t i = 0; i < m.size(); i += stride)
    cov.noalias() += (m[i] - mean) * (m[i] - mean).transpose();
  Eigen::SelfAdjointEigenSolver<Matrix3d> es(cov);
  const Vector3d ev = es.eigenvalues();
  if (!(ev(0) > 1e-6 * ev(2)))
    throw CalibrationError(
        std::string(method) +
        ": the samples lie in a plane (or on a line): rotate the sensor through more "
        "orientations");
}

// Order semi-axes so the i-th belongs to the principal axis nearest sensor axis i.
Vector3d ordered_radii(const Matrix3d& shape) {
  Eigen::SelfAdjointEigenSolver<Matrix3d> es(shape);
  const Matrix3d V = es.eigenvectors();
  const Vector3d lam = es.eigenvalues();
  Vector3d r = Vector3d::Zero();
  std::array<bool, 3> used{false, false, false};
  for (int pass = 0; pass < 3; ++pass) {
    // Greedy: the largest remaining |V(i,k)| assigns eigenvector k to sensor axis i.
    double best = -1;
    int bi = 0, bk = 0;
    for (int i = 0; i < 3; ++i) {
      if (r(i) != 0) continue;
      for (int k = 0; k < 3; ++k)
        if (!used[k] && std::abs(V(i, k)) > best) best = std::abs(V(i, k)), bi = i, bk = k;
    }
    used[bk] = true;
    r(bi) = 1.0 / std::sqrt(lam(bk));
  }
  return r;
}

Matrix3d sqrtm_spd(const Matrix3d& a) {
  Eigen::SelfAdjointEigenSolver<Matrix3d> es(a);
  return es.eigenvectors() * es.eigenvalues().cwiseSqrt().asDiagonal() *
         es.eigenvectors().transpose();
}

// The Jacobian of f at x by central differences; step h_i = 1e-6 max(|x_i|, scale).
template <typename F>
MatrixXd numeric_jacobian(F&& f, const VectorXd& x, double scale) {
  const VectorXd y0 = f(x);
  MatrixXd J(y0.size(), x.size());
  for (Eigen::Index i = 0; i < x.size(); ++i) {
    const double h = 1e-6 * std::max(std::abs(x(i)), scale);
    VectorXd lo = x, hi = x;
    lo(i) -= h, hi(i) += h;
    J.col(i) = (f(hi) - f(lo)) / (2 * h);
  }
  return J;
}

using Params = Eigen::Matrix<double, 12, 1>;  // offset, then matrix^-1 row by row
Params model_params(const Vector3d& offset, const Matrix3d& S) {
  Params p;
  p.head<3>() = offset;
  for (int r = 0; r < 3; ++r) p.segment<3>(3 + 3 * r) = S.row(r).transpose();
  return p;
}

// Least squares by a streaming QR (TSQR): rows are folded block by block into a small
// upper-triangular R, so the data stay in cache and nothing of size n is kept. Numerically it is a
// QR of the whole matrix (orthogonal transformations only), not the normal equations. Columns: p
// unknowns, then the right-hand sides.
class StreamingQr {
 public:
  StreamingQr(int unknowns, int rhs)
      : p_(unknowns),
        cols_(unknowns + rhs),
        buf_(kBlock + cols_, cols_),
        R_(MatrixXd::Zero(cols_, cols_)) {}
  /// Appends one row; `fill` writes its p + rhs entries.
  template <typename Fill>
  void add(Fill&& fill) {
    fill(buf_.row(cols_ + fill_));
    if (++fill_ == kBlock) fold();
  }
  /// Folds in another accumulator's rows (through its R): TSQR's combine step, for split passes.
  void merge(StreamingQr& other) {
    other.fold();
    for (int i = 0; i < cols_; ++i) add([&](auto row) { row = other.R_.row(i); });
  }
  /// E^T E for the residuals E = B - A X of the least-squares solution: the corner of R below the
  /// right-hand sides (Q is orthogonal, so E's Gram matrix is that of R's last rows).
  MatrixXd residual_gram() {
    fold();
    const MatrixXd R22 = R_.bottomRightCorner(cols_ - p_, cols_ - p_);
    return R22.transpose() * R22;
  }
  /// (A^T A)^-1 = R11^-1 R11^-T: times a right-hand side's residual variance, its unknowns'
  /// covariance.
  MatrixXd inverse_gram() {
    fold();
    const MatrixXd R11 = R_.topLeftCorner(p_, p_).triangularView<Eigen::Upper>();
    const MatrixXd Ri = R11.triangularView<Eigen::Upper>().solve(MatrixXd::Identity(p_, p_));
    return Ri * Ri.transpose();
  }
  /// Solution (p x rhs) of min |A X - B| and the condition number of A.
  MatrixXd solve(double* condition) {
    fold();
    const MatrixXd R11 = R_.topLeftCorner(p_, p_).triangularView<Eigen::Upper>();
    if (condition) {
      Eigen::JacobiSVD<MatrixXd> svd(R11);
      const VectorXd sv = svd.singularValues();
      *condition = sv(sv.size() - 1) > 0 ? sv(0) / sv(sv.size() - 1)
                                         : std::numeric_limits<double>::infinity();
    }
    return R11.triangularView<Eigen::Upper>().solve(R_.topRightCorner(p_, cols_ - p_));
  }

 private:
  static constexpr int kBlock = 256;
  void fold() {
    if (!fill_) return;
    buf_.topRows(cols_) = R_;
    Eigen::Ref<MatrixXd> blk = buf_.topRows(cols_ + fill_);
    Eigen::HouseholderQR<Eigen::Ref<MatrixXd>> qr(blk);  // in place
    R_ = blk.topRows(cols_).triangularView<Eigen::Upper>();
    fill_ = 0;
  }
  int p_, cols_;
  int fill_ = 0;
  MatrixXd buf_, R_;
};

// Runs body(begin, end) over [0, n) split in two halves on two threads when n is large (the bench
// PC and CI have 2 cores); below that, inline.
template <typename Body>
void split_in_two(size_t n, Body&& body) {
  if (n < 200000) {
    body(size_t{0}, n);
    return;
  }
  const size_t mid = n / 2;
  std::thread other([&] { body(mid, n); });
  body(size_t{0}, mid);
  other.join();
}

bool positive_definite(const Matrix3d& a) {
  Eigen::SelfAdjointEigenSolver<Matrix3d> es(a);
  return es.eigenvalues().minCoeff() > 0;
}

double radial_rms_pct(const Calibration& c, std::span<const Vector3d> m,
                      const std::vector<char>* keep = nullptr) {
  double s = 0;
  size_t n = 0;
  for (size_t i = 0; i < m.size(); ++i) {
    if (keep && !(*keep)[i]) continue;
    const double e = c.apply(m[i]).norm() - c.field_magnitude;
    s += e * e;
    ++n;
  }
  return n ? 100.0 * std::sqrt(s / static_cast<double>(n)) / c.field_magnitude : 0;
}

double median(std::vector<double>& v) {  // reorders v
  if (v.empty()) return 0;
  auto mid = v.begin() + static_cast<long>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

Matrix3d quadric_matrix(const VectorXd& q) {  // q: A B C D E F over u^2 v^2 w^2 2uv 2uw 2vw
  Matrix3d M;
  M << q(0), q(3), q(4), q(3), q(1), q(5), q(4), q(5), q(2);
  return M;
}

// Geometric refinement in the normalised frame: parameters centre (3) and the lower Cholesky factor
// L of the shape (6); residual = |L^T (u - c)| - 1, the radial distance in units of the radius.
struct RadialFunctor {
  using Scalar = double;
  using InputType = VectorXd;
  using ValueType = VectorXd;
  using JacobianType = MatrixXd;
  enum { InputsAtCompileTime = Eigen::Dynamic, ValuesAtCompileTime = Eigen::Dynamic };
  const std::vector<Vector3d>* u;
  int inputs() const { return 9; }
  int values() const { return static_cast<int>(u->size()); }
  /// The parameters of a centre and a shape (its lower Cholesky factor).
  static VectorXd params(const Vector3d& centre, const Matrix3d& shape) {
    const Matrix3d L = Eigen::LLT<Matrix3d>(shape).matrixL();
    VectorXd p(9);
    p.head<3>() = centre;
    p.tail<6>() << L(0, 0), L(1, 0), L(1, 1), L(2, 0), L(2, 1), L(2, 2);
    return p;
  }
  static Matrix3d lower(const VectorXd& p) {
    Matrix3d L = Matrix3d::Zero();
    L(0, 0) = p(3), L(1, 0) = p(4), L(1, 1) = p(5), L(2, 0) = p(6), L(2, 1) = p(7), L(2, 2) = p(8);
    return L;
  }
  int operator()(const VectorXd& p, VectorXd& f) const {
    const Vector3d c = p.head<3>();
    const Matrix3d Lt = lower(p).transpose();
    for (size_t i = 0; i < u->size(); ++i)
      f(static_cast<long>(i)) = (Lt * ((*u)[i] - c)).norm() - 1.0;
    return 0;
  }
  // The Jacobian in closed form (9 more residual passes per step by finite differences): with
  // d = u - c and w = L^T d, dr/dc = -L w / |w| and dr/dL(a, b) = d_a w_b / |w|.
  int df(const VectorXd& p, MatrixXd& J) const {
    const Vector3d c = p.head<3>();
    const Matrix3d L = lower(p);
    for (size_t i = 0; i < u->size(); ++i) {
      const Vector3d d = (*u)[i] - c;
      const Vector3d w = L.transpose() * d;
      const double nw = w.norm();
      const Vector3d g = nw > 0 ? Vector3d(w / nw) : Vector3d::Zero();
      const auto row = static_cast<Eigen::Index>(i);
      J.row(row).head<3>() = -(L * g).transpose();
      J(row, 3) = d(0) * g(0), J(row, 4) = d(1) * g(0), J(row, 5) = d(1) * g(1);
      J(row, 6) = d(2) * g(0), J(row, 7) = d(2) * g(1), J(row, 8) = d(2) * g(2);
    }
    return 0;
  }
};

}  // namespace

namespace {

// Robust trimming rule shared by the fits: keep residuals within 3.5 robust sigmas (MAD) of the
// median. Median and MAD come from an even subsample of at most 100k kept residuals (ample for
// a 3.5 sigma cut); `scratch` is reused across calls so large fits do not allocate per pass.
struct RobustBand {
  double median, sigma;
  bool holds(double r) const { return std::abs(r - median) <= 3.5 * sigma; }
};

RobustBand robust_band(const std::vector<double>& r, const std::vector<char>& keep,
                       std::vector<double>& scratch) {
  constexpr size_t kStatSamples = 100000;
  const auto kept = static_cast<size_t>(std::count(keep.begin(), keep.end(), 1));
  const size_t stride = std::max<size_t>(1, kept / kStatSamples);
  scratch.clear();
  size_t skip = 0;  // every stride-th kept residual, counted down (a division each was 1/10 of it)
  for (size_t i = 0; i < r.size(); ++i)
    if (keep[i] && skip-- == 0) scratch.push_back(r[i]), skip = stride - 1;
  const double med = median(scratch);
  for (auto& x : scratch) x = std::abs(x - med);
  return {med, std::max(1.4826 * median(scratch), 1e-12)};
}

size_t trim(const std::vector<double>& r, std::vector<char>& keep, std::vector<double>& scratch) {
  const RobustBand band = robust_band(r, keep, scratch);
  size_t changed = 0;
  for (size_t i = 0; i < r.size(); ++i) {
    const char k = band.holds(r[i]) ? 1 : 0;
    if (k != keep[i]) ++changed;
    keep[i] = k;
  }
  return changed;
}

}  // namespace

bool Calibration::passed() const {
  return std::all_of(quality.begin(), quality.end(), [](const QualityGate& g) { return g.pass; });
}

EllipsoidGeometry geometry_from_coefficients(const std::array<double, 9>& a, double rhs) {
  Matrix3d M;
  M << a[0], a[3] / 2, a[4] / 2, a[3] / 2, a[1], a[5] / 2, a[4] / 2, a[5] / 2, a[2];
  const Vector3d b(a[6], a[7], a[8]);
  // x^T M x + b^T x = rhs  =>  (x - C)^T M (x - C) = rhs + C^T M C with C = -M^-1 b / 2.
  const Vector3d C = -0.5 * M.fullPivLu().solve(b);
  const double ss = rhs + C.dot(M * C);
  const Matrix3d shape = M / ss;
  if (!positive_definite(shape))
    throw CalibrationError("the coefficients describe no ellipsoid (shape matrix not definite)");
  return {C, ordered_radii(shape), shape};
}

Calibration fit_paper(std::span<const Vector3d> m) {
  check_input(m, 9, "paper");
  // Eq 13, corrected: k = argmin |H k - 1|, solved by QR rather than the normal equations.
  StreamingQr qr(9, 1), qr_hi(9, 1);
  split_in_two(m.size(), [&](size_t i0, size_t i1) {
    StreamingQr& q = i0 == 0 ? qr : qr_hi;
    for (size_t i = i0; i < i1; ++i) {
      const Vector3d& v = m[i];
      q.add([&](auto row) {
        row << v.x() * v.x(), v.y() * v.y(), v.z() * v.z(), v.x() * v.y(), v.x() * v.z(),
            v.y() * v.z(), v.x(), v.y(), v.z(), 1.0;
      });
    }
  });
  qr.merge(qr_hi);
  Calibration c;
  c.method = "paper";
  c.n_samples = c.n_used = m.size();
  const VectorXd k = qr.solve(&c.condition).col(0);
  c.coefficients.assign(k.data(), k.data() + 9);
  std::array<double, 9> a{};
  std::copy(k.data(), k.data() + 9, a.begin());
  EllipsoidGeometry g;
  try {
    g = geometry_from_coefficients(a, 1.0);
  } catch (const CalibrationError&) {
    throw CalibrationError(
        "paper: the fit is degenerate (no ellipsoid): too few orientations or the ellipsoid passes "
        "through the origin; use --method ellipsoid");
  }
  c.offset = g.centre;
  c.radii = g.radii;
  // Eq 14/15: scale onto the Y axis's radius; with cross terms the per-axis factors become r_y *
  // A^1/2.
  c.field_magnitude = g.radii.y();
  c.matrix = c.field_magnitude * sqrtm_spd(g.shape);
  c.residual_rms_pct = radial_rms_pct(c, m);
  return c;
}

namespace {

// D^T D of the general quadric's design rows, accumulated a block of rows at a time (one small
// matrix product each).
struct QuadricScatter {
  static constexpr int kBlock = 256;
  Eigen::Matrix<double, 10, 10> DtD = Eigen::Matrix<double, 10, 10>::Zero();
  Eigen::Matrix<double, kBlock, 10> B;
  int fill = 0;
  void add(const Vector3d& p) {
    B.row(fill) << p.x() * p.x(), p.y() * p.y(), p.z() * p.z(), 2 * p.x() * p.y(),
        2 * p.x() * p.z(), 2 * p.y() * p.z(), 2 * p.x(), 2 * p.y(), 2 * p.z(), 1.0;
    if (++fill == kBlock) flush();
  }
  void flush() {
    DtD.noalias() += B.topRows(fill).transpose() * B.topRows(fill);
    fill = 0;
  }
};

}  // namespace

Calibration fit_ellipsoid(std::span<const Vector3d> m, double field_magnitude) {
  check_input(m, 10, "ellipsoid");
  // While the trimming settles, fit an even subsample (32k-64k samples); then every sample is
  // judged once by that model and the last algebraic fit takes every one kept, in the same pass.
  const size_t n = m.size();
  const size_t stride = std::max<size_t>(1, n / 32768);
  std::vector<Vector3d> sub;
  sub.reserve(n / stride + 1);
  for (size_t i = 0; i < n; i += stride) sub.push_back(m[i]);
  // Normalise: the fit must not depend on where the origin is, nor on the unit (the subsample's
  // mean and spread serve as well as all samples').
  Vector3d mu = Vector3d::Zero();
  for (const auto& v : sub) mu += v;
  mu /= static_cast<double>(sub.size());
  double s = 0;
  for (const auto& v : sub) s += (v - mu).squaredNorm();
  s = std::sqrt(s / static_cast<double>(sub.size()));
  for (auto& v : sub) v = (v - mu) / s;

  Vector3d centre = Vector3d::Zero();
  Matrix3d shape = Matrix3d::Identity();
  double condition = 0;
  // Algebraic fit of the general quadric: smallest eigenvector of D^T D, |q| = 1 (scale-free).
  auto algebraic = [&](const Eigen::Matrix<double, 10, 10>& DtD) {
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 10, 10>> es(DtD);
    const VectorXd q = es.eigenvectors().col(0);
    condition = std::sqrt(es.eigenvalues()(9) / std::max(es.eigenvalues()(1), 1e-300));
    const Matrix3d M = quadric_matrix(q);
    const Vector3d p(q(6), q(7), q(8));
    centre = -M.fullPivLu().solve(p);
    const double kk = centre.dot(M * centre) - q(9);
    shape = M / kk;
    if (!shape.allFinite() || !positive_definite(shape))
      throw CalibrationError(
          "ellipsoid: the best-fitting quadric is not an ellipsoid (shape matrix not definite): "
          "the samples do not cover enough orientations, or the data are not one sensor's field");
  };
  // The jump-point criterion: the radial residual under the current model, in radii.
  std::vector<char> sub_keep(sub.size(), 1);
  std::vector<double> sub_r(sub.size()), scratch;
  Matrix3d Ls = Matrix3d::Identity();
  auto radial = [&](const Vector3d& p) { return (Ls * (p - centre)).norm() - 1.0; };
  for (int iter = 0; iter < 4; ++iter) {
    QuadricScatter sc;
    for (size_t k = 0; k < sub.size(); ++k)
      if (sub_keep[k]) sc.add(sub[k]);
    sc.flush();
    algebraic(sc.DtD);
    // Trim jump points: radial residuals beyond 3.5 robust sigmas.
    Ls = sqrtm_spd(shape);
    for (size_t k = 0; k < sub.size(); ++k) sub_r[k] = radial(sub[k]);
    const size_t changed = trim(sub_r, sub_keep, scratch);
    if (changed <= sub.size() / 1000) break;  // settled: < 0.1 % flipping at the boundary
  }
  std::vector<char> keep;
  if (stride == 1) {
    keep = std::move(sub_keep);
  } else {
    const RobustBand band = robust_band(sub_r, sub_keep, scratch);
    keep.assign(n, 0);
    QuadricScatter sc, sc_hi;
    split_in_two(n, [&](size_t i0, size_t i1) {
      QuadricScatter& q = i0 == 0 ? sc : sc_hi;
      for (size_t i = i0; i < i1; ++i) {
        const Vector3d p = (m[i] - mu) / s;
        if (band.holds(radial(p))) keep[i] = 1, q.add(p);
      }
      q.flush();
    });
    sc.DtD += sc_hi.DtD;
    algebraic(sc.DtD);
  }
  // Geometric refinement (Levenberg-Marquardt) on the kept samples.
  // The algebraic fit used every sample; the geometric refinement is a small correction on top of
  // it, so an even subsample of at most kRefineSamples kept samples carries it (sigma/sqrt(20000)).
  constexpr size_t kRefineSamples = 20000;
  const auto kept = static_cast<size_t>(std::count(keep.begin(), keep.end(), 1));
  const size_t ku_stride = std::max<size_t>(1, kept / kRefineSamples);
  std::vector<Vector3d> ku;
  size_t skip = 0;
  for (size_t i = 0; i < n; ++i)
    if (keep[i] && skip-- == 0) {
      ku.push_back(stride == 1 ? sub[i] : Vector3d((m[i] - mu) / s));
      skip = ku_stride - 1;
    }
  if (ku.size() < 10)
    throw CalibrationError("ellipsoid: fewer than 10 samples left after trimming");
  {
    VectorXd p = RadialFunctor::params(centre, shape);
    RadialFunctor f{&ku};
    Eigen::LevenbergMarquardt<RadialFunctor> lm(f);
    lm.parameters.maxfev = 400;
    lm.minimize(p);
    const Matrix3d Lr = RadialFunctor::lower(p);
    const Matrix3d shape_r = Lr * Lr.transpose();
    if (p.allFinite() && positive_definite(shape_r)) {
      centre = p.head<3>();
      shape = shape_r;
    }
  }
  Calibration c;
  c.method = "ellipsoid";
  c.n_samples = m.size();
  c.n_used = kept;
  c.condition = condition;
  c.offset = mu + s * centre;
  const Matrix3d shape_x = shape / (s * s);
  c.radii = ordered_radii(shape_x);
  c.field_magnitude = field_magnitude > 0 ? field_magnitude : std::cbrt(c.radii.prod());
  c.matrix = c.field_magnitude * sqrtm_spd(shape_x);
  c.residual_rms_pct = radial_rms_pct(c, m, &keep);
  // The parameters' covariance from the refinement's Jacobian at its solution: sigma^2 (J^T J)^-1
  // over the samples it used, carried to (offset, matrix^-1) through the maps above.
  if (ku.size() > 20) {
    const VectorXd p = RadialFunctor::params(centre, shape);
    RadialFunctor f{&ku};
    VectorXd r(static_cast<Eigen::Index>(ku.size()));
    MatrixXd J(r.size(), 9);
    f(p, r);
    f.df(p, J);
    const double sigma2 = r.squaredNorm() / static_cast<double>(ku.size() - 9);
    Eigen::FullPivLU<MatrixXd> lu(J.transpose() * J);
    if (lu.isInvertible()) {
      auto to_model = [&](const VectorXd& q) -> VectorXd {
        const Matrix3d Lq = RadialFunctor::lower(q);
        const Matrix3d M = c.field_magnitude * sqrtm_spd(Lq * Lq.transpose() / (s * s));
        return model_params(mu + s * Vector3d(q.head<3>()), M.inverse());
      };
      const MatrixXd G = numeric_jacobian(to_model, p, 1.0);
      c.parameter_cov = G * (sigma2 * lu.inverse()) * G.transpose();
    }
  }
  return c;
}

namespace {

// The truth fit on the reference field in each sample's body frame, r(i) (a function, so that a
// caller with rotations need not store another array).
template <class BodyField>
Calibration fit_truth_on(std::span<const Vector3d> m, BodyField r, double field_magnitude) {
  const size_t n = m.size();
  std::vector<char> keep(n, 1);
  Matrix3d A = Matrix3d::Identity();
  Vector3d b = Vector3d::Zero();
  double condition = 0;
  std::vector<double> scratch;
  // m = A r + b: three linear least-squares problems sharing one design matrix. While the trimming
  // settles, fit an even subsample (32k-64k rows) and judge every sample by its residual; the
  // last fit takes every kept sample.
  const size_t stride = std::max<size_t>(1, n / 32768);
  Matrix3d residual_gram;  // of the last fit's rows, in sensor units: sum of e e^T, e = m - A r - b
  Eigen::Matrix4d inverse_gram;  // (X^T X)^-1 of the last fit's rows X = [r^T 1]
  size_t fit_rows = 0;
  // Residual of the current model for sample i: the jump-point criterion.
  auto residual = [&](size_t i) { return (m[i] - (A * r(i) + b)).norm(); };
  // With `judge`, each sample is first kept or dropped by its residual under the current model
  // (judging and fitting in one pass over the samples).
  auto fit = [&](size_t step, const RobustBand* judge) {
    StreamingQr qr(4, 3), qr_hi(4, 3);
    size_t rows = 0, rows_hi = 0;
    const size_t count = (n + step - 1) / step;  // rows on the grid i = k * step
    split_in_two(count, [&](size_t k0, size_t k1) {
      StreamingQr& q = k0 == 0 ? qr : qr_hi;
      size_t nr = 0;  // local: two threads bumping neighbouring counters would share a cache line
      for (size_t k = k0; k < k1; ++k) {
        const size_t i = k * step;
        if (judge) keep[i] = judge->holds(residual(i)) ? 1 : 0;
        if (keep[i]) q.add([&](auto row) { row << r(i).transpose(), 1.0, m[i].transpose(); }), ++nr;
      }
      (k0 == 0 ? rows : rows_hi) = nr;
    });
    qr.merge(qr_hi);
    rows += rows_hi;
    if (rows < 12) throw CalibrationError("truth: fewer than 12 samples left after trimming");
    const MatrixXd sol = qr.solve(&condition);  // 4 x 3: rows A^T, last row b^T
    residual_gram = qr.residual_gram();
    inverse_gram = qr.inverse_gram();
    fit_rows = rows;
    A = sol.topRows<3>().transpose();
    b = sol.row(3).transpose();
    if (!(std::abs(A.determinant()) > 1e-12 * std::pow(A.norm(), 3)) || condition > 1e10)
      throw CalibrationError(
          "truth: the attitudes do not determine the calibration (singular design): "
          "the profile needs more distinct orientations");
  };
  // The residuals of the samples on the grid i = k * step.
  auto residuals = [&](size_t step, std::vector<double>& out) {
    out.resize((n + step - 1) / step);
    split_in_two(out.size(), [&](size_t k0, size_t k1) {
      for (size_t k = k0; k < k1; ++k) out[k] = residual(k * step);
    });
  };
  // Trimming settles on the subsample (samples off it stay kept, unjudged, until the last pass) ...
  std::vector<double> sub_res;
  std::vector<char> sub_keep;
  bool fit_has_the_kept = false;  // the last fit's rows are exactly the samples now kept
  for (int iter = 0; iter < 4; ++iter) {
    fit(stride, nullptr);
    residuals(stride, sub_res);
    sub_keep.clear();
    for (size_t i = 0; i < n; i += stride) sub_keep.push_back(keep[i]);
    const size_t changed = trim(sub_res, sub_keep, scratch);
    for (size_t i = 0, k = 0; i < n; i += stride, ++k) keep[i] = sub_keep[k];
    fit_has_the_kept = stride == 1 && changed == 0;
    if (changed <= sub_res.size() / 1000) break;  // settled: < 0.1 % flipping at the boundary
  }
  // ... then every sample is judged once by that model, against the band of the kept subsample's
  // residuals, and the last fit takes every sample kept, in the same pass.
  if (stride > 1) {
    const RobustBand band = robust_band(sub_res, sub_keep, scratch);
    fit(1, &band);
    fit_has_the_kept = true;
  }
  Calibration c;
  c.method = "truth";
  c.n_samples = n;
  c.n_used = static_cast<size_t>(std::count(keep.begin(), keep.end(), 1));
  c.offset = b;
  c.condition = condition;
  c.matrix = A.inverse();
  c.field_magnitude = field_magnitude;
  // Polar decomposition A = R S: R is the sensor's misalignment on the table, S its soft iron.
  Eigen::JacobiSVD<Matrix3d> svd(A, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Matrix3d R = svd.matrixU() * svd.matrixV().transpose();
  c.definite = R.determinant() > 0;
  // Semi-axes of the raw ellipsoid: (m - b) = A r with |r| = |h|.
  c.radii = ordered_radii((A * A.transpose()).inverse() / (field_magnitude * field_magnitude));
  // R maps table-body vectors to sensor vectors: R = Rmis^T with Rmis = rotation_nb(roll, pitch,
  // yaw).
  const Matrix3d Rm = R.transpose();
  c.misalignment_deg = Vector3d(std::atan2(Rm(2, 1), Rm(2, 2)) * kDeg,
                                std::asin(std::clamp(-Rm(2, 0), -1.0, 1.0)) * kDeg,
                                std::atan2(Rm(1, 0), Rm(0, 0)) * kDeg);
  // Residual against truth per sample vector (stricter than the radial residual), kept samples:
  // calibrated, e_cal = M (m - b) - r = M e, so sum |e_cal|^2 = trace(M (sum e e^T) M^T) — from
  // the last fit's R when its rows are the kept samples (a pass over every sample saved).
  double ss = 0;
  if (fit_has_the_kept) {
    ss = (c.matrix * residual_gram * c.matrix.transpose()).trace();
  } else {
    for (size_t i = 0; i < n; ++i)
      if (keep[i]) ss += (c.apply(m[i]) - r(i)).squaredNorm();
  }
  c.residual_rms_pct = 100.0 * std::sqrt(ss / static_cast<double>(c.n_used)) / c.field_magnitude;
  // Each sensor axis j is its own regression m_j = A_j r + b_j on the same rows, so the unknowns
  // of axes j and k covary as Sigma_jk (X^T X)^-1, Sigma the residuals' covariance.
  const Matrix3d Sigma = residual_gram / static_cast<double>(fit_rows - 4);
  Eigen::Matrix<double, 12, 12> cov;
  auto index = [](int axis, int unknown) { return unknown == 3 ? axis : 3 + 3 * axis + unknown; };
  for (int j = 0; j < 3; ++j)
    for (int k = 0; k < 3; ++k)
      for (int u = 0; u < 4; ++u)
        for (int v = 0; v < 4; ++v)
          cov(index(j, u), index(k, v)) = Sigma(j, k) * inverse_gram(u, v);
  c.parameter_cov = cov;
  return c;
}

}  // namespace

Calibration fit_truth(const std::vector<Vector3d>& m, const std::vector<Matrix3d>& R_nb,
                      const Vector3d& h_n) {
  check_input(m, 12, "truth");
  if (R_nb.size() != m.size())
    throw CalibrationError("truth: " + std::to_string(m.size()) + " samples but " +
                           std::to_string(R_nb.size()) + " attitudes");
  if (!(h_n.norm() > 0)) throw CalibrationError("truth: the reference field is zero");
  // R_nb^T h_n recomputed where needed (9 multiplies) rather than stored: at 10^6 samples the
  // array costs more in page faults than it saves.
  return fit_truth_on(
      m, [&](size_t i) -> Vector3d { return R_nb[i].transpose() * h_n; }, h_n.norm());
}

Calibration fit_truth_body(const std::vector<Vector3d>& m, const std::vector<Vector3d>& h_body) {
  check_input(m, 12, "truth");
  if (h_body.size() != m.size())
    throw CalibrationError("truth: " + std::to_string(m.size()) + " samples but " +
                           std::to_string(h_body.size()) + " reference vectors");
  const double field = h_body.empty() ? 0 : h_body.front().norm();
  if (!(field > 0)) throw CalibrationError("truth: the reference field is zero");
  return fit_truth_on(
      m, [&](size_t i) -> const Vector3d& { return h_body[i]; }, field);
}

Calibration fit_truth_field(std::span<const Vector3d> m,
                            const std::function<Vector3d(size_t)>& h_body, double field_magnitude) {
  check_input(m, 12, "truth");
  if (!(field_magnitude > 0)) throw CalibrationError("truth: the reference field is zero");
  return fit_truth_on(m, h_body, field_magnitude);
}

namespace {

// Scale factors (3), then non-orthogonality xy, xz, yz (deg) of S = matrix^-1 (SoftIronParts).
Eigen::Matrix<double, 6, 1> parts_of(const Matrix3d& S) {
  Eigen::Matrix<double, 6, 1> out;
  for (int i = 0; i < 3; ++i) out(i) = S.row(i).norm();
  const int pairs[3][2] = {{0, 1}, {0, 2}, {1, 2}};
  for (int k = 0; k < 3; ++k) {
    const auto [i, j] = pairs[k];
    const double cosine = S.row(i).dot(S.row(j)) / (out(i) * out(j));
    out(3 + k) = 90.0 - std::acos(std::clamp(cosine, -1.0, 1.0)) * kDeg;
  }
  return out;
}

}  // namespace

SoftIronParts soft_iron_parts(const Calibration& c) {
  const Matrix3d S = c.matrix.inverse();
  const auto parts = parts_of(S);
  SoftIronParts out{parts.head<3>(), parts.tail<3>(), {}, {}, {}};
  if (c.parameter_cov) {
    const Eigen::Matrix<double, 12, 12>& cov = *c.parameter_cov;
    out.offset_sigma = cov.diagonal().head<3>().cwiseMax(0.0).cwiseSqrt();
    auto f = [](const VectorXd& p) -> VectorXd {
      Matrix3d Sp;
      for (int r = 0; r < 3; ++r) Sp.row(r) = p.segment<3>(3 + 3 * r).transpose();
      return parts_of(Sp);
    };
    const MatrixXd J = numeric_jacobian(f, model_params(c.offset, S), 1e-3);
    const VectorXd sd = (J * cov * J.transpose()).diagonal().cwiseMax(0.0).cwiseSqrt();
    out.scale_factors_sigma = sd.head<3>();
    out.non_orthogonality_sigma_deg = sd.tail<3>();
  }
  return out;
}

int sphere_cell(const Vector3d& direction) {
  const double nrm = direction.norm();
  if (!(nrm > 0)) return -1;
  // 6 bands of equal height in z are of equal area (Archimedes); 8 sectors each: 48 cells.
  const Vector3d u = direction / nrm;
  const int band = std::clamp(static_cast<int>((u.z() + 1.0) / 2.0 * 6.0), 0, 5);
  const double az = std::atan2(u.y(), u.x()) + M_PI;
  const int sector = std::clamp(static_cast<int>(az / (2 * M_PI) * 8.0), 0, 7);
  return band * 8 + sector;
}

double sphere_coverage(const std::vector<Vector3d>& directions) {
  std::array<bool, 48> hit{};
  for (const auto& d : directions)
    if (const int cell = sphere_cell(d); cell >= 0) hit[static_cast<size_t>(cell)] = true;
  return static_cast<double>(std::count(hit.begin(), hit.end(), true)) / 48.0;
}

void evaluate_quality(Calibration& c, std::span<const Vector3d> m, const QualityLimits& lim) {
  c.quality.clear();
  auto gate = [&](const std::string& name, double value, double limit, const std::string& rule,
                  const std::string& unit) {
    const bool pass = rule == "<=" ? value <= limit : value >= limit;
    c.quality.push_back({name, value, limit, rule, unit, pass});
  };
  std::array<bool, 48> hit{};  // sphere_coverage of the calibrated samples, without a copy of them
  for (const auto& v : m)
    if (const int cell = sphere_cell(c.apply(v)); cell >= 0) hit[static_cast<size_t>(cell)] = true;
  const double coverage = static_cast<double>(std::count(hit.begin(), hit.end(), true)) / 48.0;
  gate("sphere_coverage", coverage, lim.min_coverage, ">=", "fraction of 48 cells");
  gate("residual_rms", c.residual_rms_pct, lim.max_residual_pct, "<=", "% of field");
  if (lim.expected_field > 0) {
    const double fitted = c.method == "truth" ? c.field_magnitude : std::cbrt(c.radii.prod());
    gate("radius_vs_expected", 100.0 * std::abs(fitted / lim.expected_field - 1.0),
         lim.max_radius_error_pct, "<=", "%");
  }
  gate("condition", c.condition, lim.max_condition, "<=", "");
  gate("offset_in_range", c.offset.cwiseAbs().maxCoeff(), lim.max_offset, "<=", "data unit");
  gate("definite", c.definite ? 1.0 : 0.0, 1.0, ">=", "bool");
}

nlohmann::json to_json(const Calibration& c) {
  nlohmann::json j;
  j["method"] = c.method;
  j["n_samples"] = c.n_samples;
  j["n_used"] = c.n_used;
  j["offset"] = {c.offset.x(), c.offset.y(), c.offset.z()};
  j["matrix"] = nlohmann::json::array();
  for (int i = 0; i < 3; ++i)
    j["matrix"].push_back({c.matrix(i, 0), c.matrix(i, 1), c.matrix(i, 2)});
  j["radii"] = {c.radii.x(), c.radii.y(), c.radii.z()};
  j["field_magnitude"] = c.field_magnitude;
  j["residual_rms_pct"] = c.residual_rms_pct;
  j["condition"] = c.condition;
  if (!c.coefficients.empty()) j["coefficients"] = c.coefficients;
  const SoftIronParts parts = soft_iron_parts(c);
  auto vec = [](const Vector3d& v) { return nlohmann::json{v.x(), v.y(), v.z()}; };
  auto pairs = [](const Vector3d& v) {
    return nlohmann::json{{"xy", v.x()}, {"xz", v.y()}, {"yz", v.z()}};
  };
  j["scale_factors"] = vec(parts.scale_factors);
  j["non_orthogonality_deg"] = pairs(parts.non_orthogonality_deg);
  if (parts.offset_sigma) {
    j["offset_sigma"] = vec(*parts.offset_sigma);
    j["scale_factors_sigma"] = vec(*parts.scale_factors_sigma);
    j["non_orthogonality_sigma_deg"] = pairs(*parts.non_orthogonality_sigma_deg);
  }
  if (c.misalignment_deg)
    j["misalignment_deg"] = {{"roll", c.misalignment_deg->x()},
                             {"pitch", c.misalignment_deg->y()},
                             {"yaw", c.misalignment_deg->z()}};
  nlohmann::json q = nlohmann::json::object();
  for (const auto& g : c.quality)
    q[g.name] = {{"value", g.value},
                 {"limit", g.limit},
                 {"rule", g.rule},
                 {"unit", g.unit},
                 {"pass", g.pass}};
  j["quality"] = q;
  j["pass"] = c.passed();
  return j;
}

Calibration calibration_from_json(const nlohmann::json& j) {
  Calibration c;
  c.method = j.at("method").get<std::string>();
  for (int i = 0; i < 3; ++i) {
    c.offset(i) = j.at("offset").at(i).get<double>();
    c.radii(i) = j.at("radii").at(i).get<double>();
    for (int k = 0; k < 3; ++k) c.matrix(i, k) = j.at("matrix").at(i).at(k).get<double>();
  }
  c.field_magnitude = j.at("field_magnitude").get<double>();
  c.residual_rms_pct = j.value("residual_rms_pct", 0.0);
  c.n_samples = j.value("n_samples", size_t{0});
  c.n_used = j.value("n_used", size_t{0});
  return c;
}

}  // namespace hilbench::analysis
