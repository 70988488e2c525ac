#include "arcloop/util/version.h"

#include "arcloop/util/version_generated.h"

namespace arcloop {
std::string Version() { return ARCLOOP_VERSION; }
}  // namespace arcloop
