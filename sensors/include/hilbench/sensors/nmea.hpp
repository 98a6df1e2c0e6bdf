#pragma once
// NMEA 0183: sentence framing and a parser that merges a receiver's sentences into one fix per
// epoch. No receiver model's words: the BN-250's driver, replay and the decoders read through it.
#include <array>
#include <cstdint>
#include <deque>
#include <string>
#include <string_view>
#include <vector>

#include "hilbench/sensors/gnss.hpp"

namespace hilbench::sensors::nmea {

/// XOR of every byte between '$' and '*'.
uint8_t checksum(const std::string& body);
/// "$" + body + "*HH\r\n".
std::string sentence(const std::string& body);

/// The sentence types the parser reads, in alphabetical order (the order of summary()).
enum class SentenceType : uint8_t { kGga, kGll, kGsa, kGsv, kRmc, kTxt, kVtg, kZda, kCount };
inline constexpr std::array<std::string_view, 8> kSentenceNames = {"GGA", "GLL", "GSA", "GSV",
                                                                   "RMC", "TXT", "VTG", "ZDA"};

struct Stats {
  uint64_t bytes = 0;
  uint64_t sentences = 0;      // with a good checksum
  uint64_t bad_checksum = 0;   // counted, not used
  uint64_t unknown = 0;        // good checksum, sentence type not used
  uint64_t malformed = 0;      // good checksum, known type, fields that make no sense (not used)
  uint64_t dropped_bytes = 0;  // bytes outside any sentence (line ends between sentences are not)
  uint64_t fixes = 0;
  /// Good sentences by type, any talker (indexed by SentenceType).
  std::array<uint64_t, static_cast<size_t>(SentenceType::kCount)> by_type{};
  /// Good sentences of one type by name ("GSV"); 0 for a name the parser does not read.
  uint64_t of_type(std::string_view name) const;
  std::string summary() const;  // "GGA 23, GLL 23, GSA 44, ..."
};

/// Line reader + parser for NMEA 0183 4.0 and 4.10/4.11: GGA, RMC, VTG, GSA, GSV, GLL, ZDA, TXT
/// from any talker (GN, GP, GL, GA, GB, ...). Sentences are merged into one Fix per epoch by their
/// time tag (GGA, RMC, GLL, ZDA carry one; VTG, GSA, GSV join the epoch they arrive in): receivers
/// differ in their order (a u-blox M8 sends RMC, VTG, GGA, GSA, GSV, GLL), so an epoch ends when a
/// new time tag arrives, or at once on the sentence that ended the previous epoch.
class Parser {
 public:
  void feed(const uint8_t* data, size_t n, double t_s, std::vector<GnssFix>& out);
  /// Ends the epoch being assembled (end of a capture).
  void flush(std::vector<GnssFix>& out);
  const Stats& stats() const { return stats_; }
  /// Date (YYYY-MM-DD) of the last RMC or ZDA, empty before one arrived.
  const std::string& date() const { return date_; }
  /// TXT messages received (the last 32), e.g. "02 ANTSTATUS=OK".
  const std::deque<std::string>& texts() const { return texts_; }

  static constexpr size_t kMaxSentence = 256;  // receivers exceed NMEA's 82, but not by this much

 private:
  // The sentence's text between '$' and the line end, checksum included.
  void sentence(std::string_view s, double t_s, std::vector<GnssFix>& out);
  void close_epoch(std::vector<GnssFix>& out);
  std::string line_;  // a sentence torn across two reads (one that arrives whole is read in place)
  bool in_sentence_ = false;
  std::string date_;
  // The epoch being assembled.
  bool epoch_open_ = false;
  std::string epoch_time_;  // hhmmss.ss of its time tag, empty before one arrived
  bool epoch_position_ = false;
  bool epoch_gga_ = false;
  uint64_t epoch_last_ = 0;    // key of its last sentence ("GNGLL" as a number), 0: none
  uint64_t epoch_closer_ = 0;  // key of the sentence that ended the previous epoch
  std::array<uint16_t, 16> gsv_talkers_{};  // talkers whose GSV counted this epoch
  size_t n_gsv_talkers_ = 0;
  GnssFix fix_;
  std::deque<std::string> texts_;
  std::array<std::string_view, 18> fields_;  // the sentence being parsed: the fields read
  Stats stats_;
};

}  // namespace hilbench::sensors::nmea
