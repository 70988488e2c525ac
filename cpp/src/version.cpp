#include "arcloop/version.h"

#include "arcloop/version_generated.h"

namespace arcloop {
std::string Version() { return ARCLOOP_VERSION; }
}  // namespace arcloop
