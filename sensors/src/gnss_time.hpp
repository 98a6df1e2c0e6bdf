#pragma once
// Civil dates and GPS time, for the GNSS parser and the receiver simulator (internal).
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <string>

namespace hilbench::sensors::gnss_time {

inline constexpr int kGpsUtcLeapSeconds = 18;   // GPS - UTC since 2017-01-01 (none announced since)
inline constexpr int64_t kGpsEpochDays = 3657;  // 1980-01-06 in days since 1970-01-01

// Days since 1970-01-01 of a civil date, and back (H. Hinnant's algorithms).
inline int64_t days_from_civil(int y, unsigned m, unsigned d) {
  y -= m <= 2;
  const int64_t era = (y >= 0 ? y : y - 399) / 400;
  const auto yoe = static_cast<unsigned>(y - era * 400);
  const unsigned doy = (153 * (m + (m > 2 ? -3 : 9)) + 2) / 5 + d - 1;
  const unsigned doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
  return era * 146097 + static_cast<int64_t>(doe) - 719468;
}

struct Civil {
  int64_t year;
  unsigned month, day;
};
inline Civil civil_from_days(int64_t days) {
  days += 719468;
  const int64_t era = (days >= 0 ? days : days - 146096) / 146097;
  const auto doe = static_cast<unsigned>(days - era * 146097);
  const unsigned yoe = (doe - doe / 1460 + doe / 36524 - doe / 146096) / 365;
  const unsigned doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
  const unsigned mp = (5 * doy + 2) / 153;
  const unsigned d = doy - (153 * mp + 2) / 5 + 1;
  const unsigned m = mp < 10 ? mp + 3 : mp - 9;
  return {static_cast<int64_t>(yoe) + era * 400 + (m <= 2), m, d};
}

inline std::string civil_date(int64_t days) {
  const Civil c = civil_from_days(days);
  char b[48];
  std::snprintf(b, sizeof b, "%04lld-%02u-%02u", static_cast<long long>(c.year), c.month, c.day);
  return b;
}

inline std::string hms(double tod_s) {
  char b[16];
  std::snprintf(b, sizeof b, "%02d:%02d:%05.2f", static_cast<int>(tod_s / 3600),
                static_cast<int>(std::fmod(tod_s, 3600) / 60), std::fmod(tod_s, 60.0));
  return b;
}

}  // namespace hilbench::sensors::gnss_time
