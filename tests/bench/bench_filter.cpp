// Filter updates per second (issue 7: >= 2e7/s for the 3-state filter), the library's fixed-size
// filters side by side with the same "current" model step on dynamic-size Eigen matrices.
#include <benchmark/benchmark.h>

#include <cmath>
#include <random>

#include "hilbench/analysis/filter.hpp"

using namespace hilbench::analysis;

namespace {
constexpr size_t kN = 200000;
struct Signal {
  std::vector<double> t, z;
  Signal() {
    std::mt19937 rng(1);
    std::normal_distribution<double> n(0, 0.01);
    for (size_t i = 0; i < kN; ++i) {
      t.push_back(static_cast<double>(i) * 0.01);
      z.push_back(std::sin(0.5 * t.back()) + n(rng));
    }
  }
};
const Signal& signal() {
  static Signal s;
  return s;
}
FilterParams params(Model m, bool hold_mode = false) {
  FilterParams p;
  p.model = m, p.alpha_hz = 1, p.a_max = 2, p.sigma = 0.01;  // given: no estimation in the loop
  p.hold_mode = hold_mode;  // the 3-state filter alone unless asked for the IMM
  return p;
}
}  // namespace

// Updates through the library's filter (fixed-size Eigen), one sample at a time.
static void BM_FixedSizeUpdate(benchmark::State& state) {
  const auto m = static_cast<Model>(state.range(0));
  const auto& s = signal();
  std::vector<double> out(kN);
  for (auto _ : state) {
    CausalFilter f(params(m), 1.0);
    for (size_t k = 0; k < kN; ++k) out[k] = f.update(s.t[k], s.z[k]).x;
    benchmark::DoNotOptimize(out.data());
  }
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations() * kN));
  state.SetLabel(model_name(m));
}
// The default current filter: the IMM (stationary hold, cruise and full current), three 3-state
// filters and their mixing per sample.
static void BM_FixedSizeUpdateHoldImm(benchmark::State& state) {
  const auto& s = signal();
  std::vector<double> out(kN);
  for (auto _ : state) {
    CausalFilter f(params(Model::kCurrent, true), 1.0);
    for (size_t k = 0; k < kN; ++k) out[k] = f.update(s.t[k], s.z[k]).x;
    benchmark::DoNotOptimize(out.data());
  }
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations() * kN));
  state.SetLabel("hold + cruise + current (IMM)");
}
BENCHMARK(BM_FixedSizeUpdateHoldImm)->Unit(benchmark::kMillisecond);

BENCHMARK(BM_FixedSizeUpdate)
    ->Arg(static_cast<int>(Model::kCurrent))
    ->Arg(static_cast<int>(Model::kSinger))
    ->Arg(static_cast<int>(Model::kCa))
    ->Arg(static_cast<int>(Model::kCv))
    ->Unit(benchmark::kMillisecond);

// The whole batch call (interval checks, gap detection, result arrays) for comparison.
static void BM_RunFilterBatch(benchmark::State& state) {
  const auto m = static_cast<Model>(state.range(0));
  const auto& s = signal();
  for (auto _ : state) benchmark::DoNotOptimize(run_filter(s.t, s.z, params(m)));
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations() * kN));
  state.SetLabel(model_name(m));
}
BENCHMARK(BM_RunFilterBatch)
    ->Arg(static_cast<int>(Model::kCurrent))
    ->Arg(static_cast<int>(Model::kSinger))
    ->Arg(static_cast<int>(Model::kCa))
    ->Arg(static_cast<int>(Model::kCv))
    ->Unit(benchmark::kMillisecond);

// The baseline: the current model's predict + Joseph update on dynamic-size matrices (same matrices
// from singer_discrete, same adaptive variance; no gate, uniform T).
static void BM_DynamicSizeCurrent(benchmark::State& state) {
  const auto& s = signal();
  const FilterParams p = params(Model::kCurrent);
  const auto d = singer_discrete(p.alpha_hz, 0.01);
  const Eigen::MatrixXd F0 = d.F, Qs = d.Q;
  const Eigen::VectorXd U = d.U;
  std::vector<double> out(kN);
  for (auto _ : state) {
    Eigen::VectorXd x = Eigen::VectorXd::Zero(3);
    x(0) = s.z[0];
    Eigen::MatrixXd P = Eigen::MatrixXd::Identity(3, 3);
    const double R = p.sigma * p.sigma;
    for (size_t k = 1; k < kN; ++k) {
      const double room = std::max(p.a_max - std::abs(x(2)), 0.2 * p.a_max);
      Eigen::MatrixXd F = F0;
      F.col(2) += U;
      const Eigen::MatrixXd Q = 2 * p.alpha_hz * ((4 - M_PI) / M_PI * room * room) * Qs;
      x = F * x;
      P = F * P * F.transpose() + Q;
      const double S = P(0, 0) + R;
      const Eigen::VectorXd K = P.col(0) / S;
      Eigen::MatrixXd IKH = Eigen::MatrixXd::Identity(3, 3);
      IKH.col(0) -= K;
      x += K * (s.z[k] - x(0));
      P = IKH * P * IKH.transpose() + K * R * K.transpose();
      out[k] = x(0);
    }
    benchmark::DoNotOptimize(out.data());
  }
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations() * kN));
}
BENCHMARK(BM_DynamicSizeCurrent)->Unit(benchmark::kMillisecond);
