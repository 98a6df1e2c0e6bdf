#pragma once
// The allocator settings of the hilbench executable, shared with the benchmarks that time what it
// runs (tests/bench/bench_calibration.cpp), so that they measure the product as it runs.
#include <malloc.h>

namespace hilbench::app {

/// Large arrays (a CSV's columns, a fit's matrices) come and go in one command: keep freed memory
/// for the next one instead of handing it back and faulting it in again page by page (on this VM a
/// page fault costs ~6 us: 1/4 of `calibrate` on 10^6 rows went to them).
inline void keep_freed_memory() {
  mallopt(M_MMAP_THRESHOLD, 256 << 20);
  mallopt(M_TRIM_THRESHOLD, 512 << 20);
}

/// Hands freed memory back to the system: after a long run's stage that freed arrays the next
/// stage does not reuse in place (kept_freed_memory keeps them otherwise, and an 8 h run's samples
/// are 140 MB).
inline void release_freed_memory() {
  malloc_trim(0);
}

}  // namespace hilbench::app
