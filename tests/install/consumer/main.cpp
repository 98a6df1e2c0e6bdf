// Fits the ellipsoid of a known hard and soft iron with the installed library: prints the offset
// found, exits 1 when it is not the one put in.
#include <cmath>
#include <cstdio>
#include <vector>

#include "hilbench/analysis/calibration.hpp"

int main() {
  const Eigen::Vector3d offset_gauss(0.12, -0.05, 0.30);
  Eigen::Matrix3d soft;
  soft << 1.10, 0.02, 0.00, 0.02, 0.95, 0.01, 0.00, 0.01, 1.03;
  std::vector<Eigen::Vector3d> raw;
  for (int i = 0; i < 40; ++i)
    for (int j = 1; j < 20; ++j) {
      const double az = 2 * M_PI * i / 40, el = M_PI * j / 20 - M_PI / 2;
      const Eigen::Vector3d h(0.5 * std::cos(el) * std::cos(az), 0.5 * std::cos(el) * std::sin(az),
                              0.5 * std::sin(el));
      raw.push_back(soft * h + offset_gauss);
    }
  const auto cal = hilbench::analysis::fit_ellipsoid(raw, 0.5);
  const double error_gauss = (cal.offset - offset_gauss).norm();
  std::printf("offset %.6f %.6f %.6f G (error %.2e G), %zu samples\n", cal.offset.x(),
              cal.offset.y(), cal.offset.z(), error_gauss, raw.size());
  return error_gauss < 1e-9 ? 0 : 1;
}
