#pragma once
#include <string>

namespace arcloop {
/// The project version (CMake's PROJECT_VERSION), e.g. "0.1.0".
std::string Version();
}  // namespace arcloop
