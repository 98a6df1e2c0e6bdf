#pragma once
// Kinematic Kalman filters on one scalar signal, state [x, x', x''] (fixed-size Eigen):
//  - current: Zhou's "current" statistical model (Li et al. 2023 eqs 17-23): Singer dynamics with
//             the current mean acceleration as input and an adaptive acceleration variance; by
//             default mixed (IMM) with a stationary model for the table's holds
//  - singer:  Singer model, fixed acceleration variance
//  - ca:      constant acceleration (white jerk)
//  - cv:      constant velocity (white acceleration), acceleration held at zero
// Exact discrete matrices with the small alpha*T limit handled, Joseph-form update, sample
// intervals from the timestamps, an innovation gate for jump points, and gaps that restart the
// filter.
#include <Eigen/Dense>
#include <array>
#include <span>
#include <string>
#include <vector>

namespace hilbench::analysis {

enum class Model { kCurrent, kSinger, kCa, kCv };
Model parse_model(const std::string& name);  // current | singer | ca | cv
const char* model_name(Model m);

struct FilterParams {
  Model model = Model::kCurrent;
  double alpha_hz = 0;      // maneuver frequency (1/s); 0: default (see estimate_params)
  double a_max = 0;         // maximum |x''|, signal unit / s^2; 0: estimated from the data
  double sigma = 0;         // measurement noise std, signal unit; 0: estimated from the data
  double gate_sigma = 4.0;  // innovation gate: |nu| > gate_sigma * sqrt(S) is a jump point
  int max_rejects = 3;      // this many rejections in a row is a real step: accept and re-converge
  double gap_factor = 10;  // an interval above gap_factor x the median interval restarts the filter
  /// current only: run it as an IMM of three modes, a stationary "hold" model, a "cruise" current
  /// model (a_max / 30: a constant rate between a move's corners) and the full current model (a
  /// turntable alternates holds, cruises and corners); false: the paper's single current-model
  /// filter. The RTS smoother always runs the single current model.
  bool hold_mode = true;
};

struct FilterResult {
  std::vector<double> x;       // filtered value, one per input sample
  std::vector<double> var;     // its variance
  std::vector<char> rejected;  // 1 where the innovation gate rejected the measurement
  size_t n_rejected = 0;
  size_t n_restarts = 0;           // gaps that restarted the filter
  FilterParams used;               // with every estimated value filled in
  std::vector<std::string> notes;  // what was estimated and why (for the user)
  double mean_nis = 0;             // mean normalised innovation squared over accepted samples
};

/// A signal's typical peak acceleration, robust to noise and jump points: the 99th percentile of
/// |x''| from a Savitzky-Golay second derivative at the shortest window (0.05 ... 3.2 s) whose
/// noise (known from sigma) is at most a quarter of it, the noise removed in quadrature. p99 = 0
/// and window_s = 0 when no window sees anything above the noise.
struct PeakAcceleration {
  double p99 = 0;       // signal unit / s^2
  double window_s = 0;  // the window it was measured with
};
PeakAcceleration estimate_peak_acceleration(std::span<const double> t, std::span<const double> z,
                                            double sigma);

/// The causal filter, one sample at a time (online use; run_filter drives it over a series).
/// `params` must be complete (see estimate_params); an interval longer than gap_s restarts the
/// filter.
class CausalFilter {
 public:
  CausalFilter(const FilterParams& params, double gap_s);

  struct Output {
    double x = 0, var = 0;   // estimate and its variance (valid only when `valid`)
    bool valid = false;      // the filter holds an estimate (false before the first finite sample)
    bool rejected = false;   // the innovation gate rejected this measurement (a jump point)
    bool restarted = false;  // a gap or a real step restarted the filter here
  };
  /// One sample at t_s (strictly after the previous one); z NaN predicts only.
  Output update(double t_s, double z);

  size_t rejected() const { return n_rejected_; }
  size_t restarts() const { return n_restarts_; }
  double mean_nis() const { return nis_n_ ? nis_sum_ / static_cast<double>(nis_n_) : 0; }

  // The last update's prediction and posterior, for the smoother.
  const Eigen::Vector3d& x_pred() const { return x_pred_; }
  const Eigen::Matrix3d& P_pred() const { return P_pred_; }
  const Eigen::Matrix3d& F() const { return F_; }
  const Eigen::Vector3d& x_post() const { return x_; }
  const Eigen::Matrix3d& P_post() const { return P_; }

 private:
  void init_at(double z);
  void set_step(double T);

  FilterParams p_;
  double gap_s_, R_, sig_m2_;
  Eigen::Vector3d x_ = Eigen::Vector3d::Zero(), x_pred_ = Eigen::Vector3d::Zero();
  Eigen::Matrix3d P_ = Eigen::Matrix3d::Zero(), P_pred_ = Eigen::Matrix3d::Zero();
  Eigen::Matrix3d F_ = Eigen::Matrix3d::Identity(), Q_unit_ = Eigen::Matrix3d::Zero();
  Output update_imm(double T, double z, bool have);
  enum class Gate { kAccept, kReject, kRestart };
  Gate gate(double nis, double z, Output& o);

  double T_ = -1, q_scale_ = 0;  // Q = q_scale * Q_unit (current: times its adaptive variance)
  // The IMM (current with hold_mode): each mode's state and weight, in the order hold, cruise,
  // full; the full mode's state is also x_, P_ (what the accessors above show).
  static constexpr size_t kModes = 3;
  bool imm_ = false;
  std::array<Eigen::Vector3d, kModes> xm_{};
  std::array<Eigen::Matrix3d, kModes> Pm_{};
  std::array<double, kModes> mu_{};
  double t_last_ = 0;
  bool initialised_ = false;
  int rejects_in_row_ = 0;
  size_t n_rejected_ = 0, n_restarts_ = 0, nis_n_ = 0;
  double nis_sum_ = 0;
};

/// Fills in sigma, a_max and alpha when zero: sigma from third differences (robust MAD), a_max from
/// the heavily smoothed second derivative, alpha = 1/s default. Throws std::invalid_argument on bad
/// input (sizes, too few samples, non-increasing or non-finite time).
FilterParams estimate_params(std::span<const double> t_s, std::span<const double> z, FilterParams p,
                             std::vector<std::string>* notes = nullptr);
/// The same, using z's storage as its scratch (z is left overwritten): a long series is not copied.
FilterParams estimate_params(std::span<const double> t_s, std::vector<double>&& z, FilterParams p,
                             std::vector<std::string>* notes = nullptr);
/// The median interval between successive times: the filter's gap threshold is gap_factor times
/// it (run_filter; a caller driving CausalFilter itself uses the same).
double median_interval(std::span<const double> t_s);

/// Runs the causal filter. NaN measurements are skipped (prediction only), never propagated.
FilterResult run_filter(const std::vector<double>& t_s, const std::vector<double>& z,
                        const FilterParams& params);

/// Rauch-Tung-Striebel smoother over the same model (offline, after a run).
FilterResult run_smoother(const std::vector<double>& t_s, const std::vector<double>& z,
                          const FilterParams& params);

// Exposed for tests: the discrete Singer matrices.
struct SingerDiscrete {
  Eigen::Matrix3d F;
  Eigen::Matrix3d Q;  // Q_singer: multiply by 2 * alpha * sigma_a^2
  Eigen::Vector3d U;  // input vector of the current model
};
SingerDiscrete singer_discrete(double alpha, double T);

}  // namespace hilbench::analysis
