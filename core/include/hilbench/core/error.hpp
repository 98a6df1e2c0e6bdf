#pragma once
// The base of every error hilbench raises itself (a device, a link, a limit, a file, a profile):
// its message is meant for the operator and names what failed. What is not one (bad_alloc, a
// library's own) is a defect or the host's trouble.
#include <stdexcept>

namespace hilbench {

class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace hilbench
