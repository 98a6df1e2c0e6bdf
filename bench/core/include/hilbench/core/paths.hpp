#pragma once
// Where hilbench finds its data. Environment variables override the build's defaults so an
// installed or relocated binary still finds them.
#include <string>

namespace hilbench::core {

/// The fixtures folder (profiles, simulator configs, WMM coefficients): $HILBENCH_FIXTURES or the
/// source tree's fixtures/.
std::string fixtures_dir();
/// The folder holding GeographicLib-format magnetic models (wmm2025.wmm + .cof): $HILBENCH_MAGNETIC
/// or the build's share/magnetic, converted from fixtures/wmm/WMM2025.COF at build time.
std::string magnetic_dir();
/// The station view's page (index.html, its script and style): $HILBENCH_WEB or the source tree's
/// station/web/.
std::string web_dir();

}  // namespace hilbench::core
