// Converts NOAA's WMM .COF coefficient file into GeographicLib's magnetic model format: a `.wmm`
// metadata file and a `.wmm.cof` binary (8-byte ID, then per model: int32 N, M and the C and S
// coefficients as little-endian doubles in column-major order, m outer and n inner). Two models:
// the main field at the epoch and its secular variation (nT/year), as GeographicLib's linear
// models. Run at build time: wmm_cof_convert IN.COF OUT_DIR NAME
#include <cstdint>
#include <cstring>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

int main(int argc, char** argv) {
  if (argc != 4) {
    std::cerr << "usage: wmm_cof_convert IN.COF OUT_DIR NAME\n";
    return 2;
  }
  std::ifstream in(argv[1]);
  if (!in) {
    std::cerr << argv[1] << ": cannot open\n";
    return 1;
  }
  const std::string dir = argv[2], name = argv[3];
  std::string line;
  std::getline(in, line);
  double epoch = 0;
  std::string model, release;
  std::istringstream(line) >> epoch >> model >> release;  // "2025.0  WMM-2025  11/13/2024"
  if (epoch <= 0 || model.empty()) {
    std::cerr << argv[1] << ":1: expected 'EPOCH NAME DATE' header\n";
    return 1;
  }
  constexpr int N = 12;
  auto idx = [](int n, int m) { return m * N - m * (m - 1) / 2 + n; };  // GeographicLib's index
  const int csize = (N + 1) * (N + 2) / 2;
  std::vector<double> g(csize, 0), h(csize, 0), gd(csize, 0), hd(csize, 0);
  int line_no = 1, rows = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (line.find("9999") != std::string::npos) break;
    int n, m;
    double a, b, c, d;
    if (!(std::istringstream(line) >> n >> m >> a >> b >> c >> d) || n < 1 || n > N || m < 0 ||
        m > n) {
      std::cerr << argv[1] << ":" << line_no << ": expected 'n m g h g_dot h_dot'\n";
      return 1;
    }
    g[idx(n, m)] = a, h[idx(n, m)] = b, gd[idx(n, m)] = c, hd[idx(n, m)] = d;
    ++rows;
  }
  if (rows != csize - 1) {
    std::cerr << argv[1] << ": " << rows << " coefficient rows, expected " << csize - 1 << "\n";
    return 1;
  }
  // MM/DD/YYYY -> YYYY-MM-DD
  const std::string date =
      release.size() == 10
          ? release.substr(6, 4) + "-" + release.substr(0, 2) + "-" + release.substr(3, 2)
          : release;
  const std::string id = "WMM" + std::to_string(static_cast<int>(epoch)) + "A";
  std::ofstream meta(dir + "/" + name + ".wmm");
  meta << "WMMF-1\n"
       << "Name            " << name << "\n"
       << "Description     World Magnetic Model " << static_cast<int>(epoch) << "\n"
       << "URL             https://www.ncei.noaa.gov/products/world-magnetic-model\n"
       << "Publisher       National Centers for Environmental Information (NOAA) and BGS\n"
       << "ReleaseDate     " << date << "\n"
       << "ConversionDate  build time, by hilbench wmm_cof_convert\n"
       << "DataVersion     1\n"
       << "Radius          6371200\n"
       << "NumModels       1\n"
       << "Epoch           " << epoch << "\n"
       << "DeltaEpoch      5\n"
       << "MinTime         " << epoch << "\n"
       << "MaxTime         " << epoch + 5 << "\n"
       << "MinHeight       -1000\n"
       << "MaxHeight       850000\n"
       << "Normalization   Schmidt\n"
       << "ByteOrder       little\n"
       << "ID              " << id << "\n";
  std::ofstream cof(dir + "/" + name + ".wmm.cof", std::ios::binary);
  cof.write(id.data(), 8);
  auto put_model = [&](const std::vector<double>& c, const std::vector<double>& s) {
    const int32_t nm[2] = {N, N};
    cof.write(reinterpret_cast<const char*>(nm), sizeof nm);
    cof.write(reinterpret_cast<const char*>(c.data()),
              static_cast<std::streamsize>(c.size() * sizeof(double)));
    // S has no m = 0 column: it starts at index(1, 1) = N + 1.
    cof.write(reinterpret_cast<const char*>(s.data() + N + 1),
              static_cast<std::streamsize>((s.size() - (N + 1)) * sizeof(double)));
  };
  put_model(g, h);
  put_model(gd, hd);
  if (!meta || !cof) {
    std::cerr << dir << ": write failed\n";
    return 1;
  }
  return 0;
}
