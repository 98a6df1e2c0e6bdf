#pragma once
// Where hilbench finds its data: an environment variable, else an installed program's
// PREFIX/share/hilbench (found from /proc/self/exe: the prefix can move), else the build's source
// and build trees.
#include <string>

namespace hilbench::app {

/// The fixtures folder (profiles, simulator configs, stations, tables, WMM coefficients):
/// $HILBENCH_FIXTURES, PREFIX/share/hilbench, or the source tree's fixtures/.
std::string fixtures_dir();
/// The folder holding GeographicLib-format magnetic models (wmm2025.wmm + .cof):
/// $HILBENCH_MAGNETIC, PREFIX/share/hilbench/magnetic, or the build's share/magnetic, converted
/// from fixtures/wmm/WMM2025.COF at build time.
std::string magnetic_dir();
/// The station view's page (index.html, its script and style): $HILBENCH_WEB,
/// PREFIX/share/hilbench/web, or the source tree's station/web/.
std::string web_dir();

}  // namespace hilbench::app
