// Fitting 10^6 samples with each calibration method (issue 6: target <= 0.1 s each and >= 5x
// numpy's lstsq on the same design matrix; tests/bench/numpy_lstsq.py times numpy on it). Figures
// only.
#include <benchmark/benchmark.h>

#include <random>

#include "hilbench/analysis/attitude.hpp"
#include "hilbench/analysis/calibration.hpp"
#include "hilbench/app/memory.hpp"

using namespace hilbench::analysis;
using Eigen::Matrix3d;
using Eigen::Vector3d;

namespace {
// The bench's situation: attitudes spread over the sphere, WMM-like field, soft and hard iron,
// noise.
struct Data {
  std::vector<Vector3d> m;
  std::vector<Matrix3d> R;
  Vector3d h_n{0.28, -0.07, 0.47};
  explicit Data(size_t n) {
    std::mt19937_64 rng(42);
    std::uniform_real_distribution<double> u(-180, 180), p(-85, 85);
    std::normal_distribution<double> noise(0, 0.002);
    Matrix3d S;
    S << 1.05, 0.03, -0.02, 0.03, 0.97, 0.01, -0.02, 0.01, 1.02;
    const Vector3d b(0.12, -0.08, 0.05);
    m.reserve(n);
    R.reserve(n);
    for (size_t i = 0; i < n; ++i) {
      R.push_back(rotation_nb(u(rng), p(rng), u(rng)));
      m.push_back(S * (R.back().transpose() * h_n) + b +
                  Vector3d(noise(rng), noise(rng), noise(rng)));
    }
  }
};
const Data& data(size_t n) {
  static Data d(n);
  return d;
}
constexpr size_t kN = 1'000'000;
}  // namespace

static void BM_FitPaper(benchmark::State& state) {
  const auto& d = data(kN);
  for (auto _ : state) benchmark::DoNotOptimize(fit_paper(d.m));
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations() * kN));
}
BENCHMARK(BM_FitPaper)->Unit(benchmark::kMillisecond)->UseRealTime();

static void BM_FitEllipsoid(benchmark::State& state) {
  const auto& d = data(kN);
  for (auto _ : state) benchmark::DoNotOptimize(fit_ellipsoid(d.m, d.h_n.norm()));
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations() * kN));
}
BENCHMARK(BM_FitEllipsoid)->Unit(benchmark::kMillisecond)->UseRealTime();

static void BM_FitTruth(benchmark::State& state) {
  const auto& d = data(kN);
  for (auto _ : state) benchmark::DoNotOptimize(fit_truth(d.m, d.R, d.h_n));
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations() * kN));
}
BENCHMARK(BM_FitTruth)->Unit(benchmark::kMillisecond)->UseRealTime();

// The truth fit as the run's analysis calls it: on the body-frame reference field R^T h_n, the
// same numbers numpy's design matrix is built from (numpy_lstsq.py).
static void BM_FitTruthBody(benchmark::State& state) {
  const auto& d = data(kN);
  std::vector<Vector3d> h_body;
  h_body.reserve(kN);
  for (const auto& R : d.R) h_body.push_back(R.transpose() * d.h_n);
  for (auto _ : state) benchmark::DoNotOptimize(fit_truth_body(d.m, h_body));
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations() * kN));
}
BENCHMARK(BM_FitTruthBody)->Unit(benchmark::kMillisecond)->UseRealTime();

// Under the hilbench executable's allocator settings: the fits' matrices reuse freed memory there
// instead of faulting fresh pages in (the LM step's Jacobian alone is 1.4 MB).
int main(int argc, char** argv) {
  hilbench::app::keep_freed_memory();
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
