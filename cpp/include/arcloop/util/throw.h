#pragma once
// Preconditions that cannot be switched off (after Drake's DRAKE_THROW_UNLESS): for
// config, URDF, set-up and binding input. Never used on the per-frame path.
#include <sstream>
#include <stdexcept>
#include <string>

namespace arcloop {

/// Input that violates a documented precondition (maps to Python's ValueError).
class InvalidArgument : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

namespace internal {
template <typename... Args>
[[noreturn]] void ThrowInvalid(const char* condition, const char* file, int line, Args&&... args) {
  std::ostringstream os;
  (os << ... << args);
  std::string msg = os.str();
  if (msg.empty()) msg = std::string("condition failed: ") + condition;
  else msg += std::string(" (condition failed: ") + condition + ")";
  (void)file;
  (void)line;
  throw InvalidArgument(msg);
}
}  // namespace internal

}  // namespace arcloop

/// Throws arcloop::InvalidArgument with the streamed message unless `cond` holds.
#define ARCLOOP_THROW_UNLESS(cond, ...)                                                  \
  do {                                                                                   \
    if (!(cond)) ::arcloop::internal::ThrowInvalid(#cond, __FILE__, __LINE__, ##__VA_ARGS__); \
  } while (0)
