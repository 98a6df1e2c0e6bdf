#include "hilbench/bench/names.hpp"
#include "hilbench/core/error.hpp"

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <stdexcept>

namespace hilbench::bench {

namespace {

// Unicode categories Cc, Cf, Zl and Zp (Unicode 15 Cf list).
bool control_or_format(uint32_t c) {
  if (c < 0x20 || (c >= 0x7F && c <= 0x9F)) return true;  // Cc
  if (c == 0x2028 || c == 0x2029) return true;            // Zl, Zp
  static constexpr uint32_t kCf[][2] = {{0x00AD, 0x00AD},   {0x0600, 0x0605},   {0x061C, 0x061C},
                                        {0x06DD, 0x06DD},   {0x070F, 0x070F},   {0x0890, 0x0891},
                                        {0x08E2, 0x08E2},   {0x180E, 0x180E},   {0x200B, 0x200F},
                                        {0x202A, 0x202E},   {0x2060, 0x2064},   {0x2066, 0x206F},
                                        {0xFEFF, 0xFEFF},   {0xFFF9, 0xFFFB},   {0x110BD, 0x110BD},
                                        {0x110CD, 0x110CD}, {0x13430, 0x1343F}, {0x1BCA0, 0x1BCA3},
                                        {0x1D173, 0x1D17A}, {0xE0001, 0xE0001}, {0xE0020, 0xE007F}};
  for (const auto& r : kCf)
    if (c >= r[0] && c <= r[1]) return true;
  return false;
}

bool blank(uint32_t c) {
  return c == ' ' || c == 0xA0 || c == 0x1680 || (c >= 0x2000 && c <= 0x200A) || c == 0x202F ||
         c == 0x205F || c == 0x3000;
}

}  // namespace

std::string serial_problem(const std::string& s) {
  if (s.empty()) return "a serial number cannot be empty";
  if (s.size() > 64) return "a serial number has at most 64 characters";
  bool only_blank = true;
  for (size_t i = 0; i < s.size();) {
    const auto b = static_cast<unsigned char>(s[i]);
    const int n = b < 0x80 ? 1 : (b >> 5) == 6 ? 2 : (b >> 4) == 14 ? 3 : (b >> 3) == 30 ? 4 : 0;
    if (n == 0 || i + static_cast<size_t>(n) > s.size())
      return "a serial number must be UTF-8 text";
    uint32_t c = n == 1 ? b : b & (0xFF >> (n + 1));
    for (int k = 1; k < n; ++k) {
      const auto x = static_cast<unsigned char>(s[i + static_cast<size_t>(k)]);
      if ((x >> 6) != 2) return "a serial number must be UTF-8 text";
      c = c << 6 | (x & 0x3F);
    }
    const uint32_t least[] = {0, 0, 0x80, 0x800, 0x10000};
    if (c < least[n] || c > 0x10FFFF || (c >= 0xD800 && c <= 0xDFFF))
      return "a serial number must be UTF-8 text";
    if (control_or_format(c)) {
      char u[16];
      std::snprintf(u, sizeof u, "U+%04X", c);
      return std::string("the serial number holds a control or format character (") + u + ")";
    }
    only_blank = only_blank && blank(c);
    i += static_cast<size_t>(n);
  }
  if (only_blank) return "a serial number cannot be only spaces";
  return "";
}

std::string folder_name(const std::string& s) {
  if (s == "." || s == "..") return s == "." ? "%2E" : "%2E%2E";
  std::string out;
  for (char c : s) {
    if (c == '/')
      out += "%2F";
    else if (c == '\\')
      out += "%5C";
    else if (c == '%')
      out += "%25";
    else
      out += c;
  }
  return out;
}

std::string unit_dir_of_manifest(const std::string& dir) {
  bool ok = !dir.empty() && dir[0] != '/';
  size_t start = 0;
  while (ok && start <= dir.size()) {
    const size_t end = std::min(dir.find('/', start), dir.size());
    const std::string part = dir.substr(start, end - start);
    ok = part != ".." && (part != "." || dir == ".") && !part.empty();
    start = end + 1;
  }
  if (!ok) throw Error("manifest.json: a unit's dir '" + dir + "' is not a folder inside the run");
  return dir;
}

}  // namespace hilbench::bench
