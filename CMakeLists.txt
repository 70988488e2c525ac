cmake_minimum_required(VERSION 3.22)
project(arcloop VERSION 0.1.0 LANGUAGES CXX)

# One build: the core library, the daemon arcloopd, the GoogleTest suites and the
# Python extension arcloop.core. tools/setup.sh configures it against the venv's
# Python and pybind11 (see README "Set-up").

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(ARCLOOP_WERROR "Treat warnings as errors" ON)
option(ARCLOOP_BUILD_TESTS "Build the GoogleTest suites" ON)
option(ARCLOOP_BUILD_BENCH "Build the benchmarks in bench/" ON)

set(ARCLOOP_WARNINGS -Wall -Wextra)
if(ARCLOOP_WERROR)
  list(APPEND ARCLOOP_WARNINGS -Werror)
endif()

# ---- dependencies (Debian packages, see tools/setup.sh) -------------------------------
find_package(Eigen3 3.3 REQUIRED CONFIG)
# calib3d: cv::undistortPoints / cv::projectPoints for the camera model.
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs videoio calib3d)
find_package(NLopt REQUIRED CONFIG PATHS /usr/lib/x86_64-linux-gnu/cmake/nlopt_cxx /usr/lib/aarch64-linux-gnu/cmake/nlopt_cxx)
find_package(orocos_kdl REQUIRED)
find_package(urdfdom REQUIRED)
find_package(Threads REQUIRED)
# nlohmann/json: JSON for the daemon's messages and config (header-only, Debian's nlohmann-json3-dev).
find_package(nlohmann_json 3 REQUIRED)
find_package(Python 3.11 REQUIRED COMPONENTS Interpreter Development.Embed Development.Module)
find_package(pybind11 CONFIG REQUIRED)
# Aravis 0.8, the GigE Vision library of the daemon's genicam camera source (Debian libaravis-dev;
# its aravis-0.8.pc also needs libusb-1.0-0-dev, which the -dev package does not pull in).
find_package(PkgConfig REQUIRED)
pkg_check_modules(ARAVIS REQUIRED IMPORTED_TARGET aravis-0.8)

if(TARGET NLopt::nlopt_cxx)
  set(ARCLOOP_NLOPT NLopt::nlopt_cxx)
else()
  set(ARCLOOP_NLOPT NLopt::nlopt)
endif()

# ---- core library -----------------------------------------------------------------
# One folder per stage of the loop, the same in cpp/include/arcloop/, cpp/src/ and cpp/tests/:
# model, optimizer, kinematics, dx200, camera, flame, height, bus, daemon, util. Every area's
# sources are the core, except the embedded-Python Zenoh bus (arcloop_bus), the daemon's wiring
# (cpp/src/daemon/) and the Python bindings (cpp/src/python/).
set(ARCLOOP_CORE_AREAS model optimizer kinematics dx200 camera flame height bus util)
set(ARCLOOP_CORE_SOURCES)
foreach(area ${ARCLOOP_CORE_AREAS})
  file(GLOB area_sources CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/cpp/src/${area}/*.cpp)
  list(APPEND ARCLOOP_CORE_SOURCES ${area_sources})
endforeach()
set(ARCLOOP_BUS_SOURCES ${PROJECT_SOURCE_DIR}/cpp/src/bus/zenoh_bus.cpp ${PROJECT_SOURCE_DIR}/cpp/src/bus/embedded_python.cpp)
list(REMOVE_ITEM ARCLOOP_CORE_SOURCES ${ARCLOOP_BUS_SOURCES})
configure_file(cpp/src/util/version.h.in ${PROJECT_BINARY_DIR}/generated/arcloop/util/version_generated.h @ONLY)

add_library(arcloop_core STATIC ${ARCLOOP_CORE_SOURCES})
target_include_directories(arcloop_core PUBLIC
  ${PROJECT_SOURCE_DIR}/cpp/include
  ${PROJECT_BINARY_DIR}/generated
  ${orocos_kdl_INCLUDE_DIRS})
target_link_libraries(arcloop_core PUBLIC
  Eigen3::Eigen ${OpenCV_LIBS} ${ARCLOOP_NLOPT} ${orocos_kdl_LIBRARIES}
  urdfdom::urdfdom_model nlohmann_json::nlohmann_json Threads::Threads)
target_compile_options(arcloop_core PRIVATE ${ARCLOOP_WARNINGS})
# The twin's rasterizer: sqrt without errno lets its halo loop vectorize (sqrt and division stay
# correctly rounded, so the pixels are the same; the twin's per-frame cost, docs/benchmarks.md).
set_source_files_properties(${PROJECT_SOURCE_DIR}/cpp/src/camera/ir_rasterizer.cpp PROPERTIES
                            COMPILE_OPTIONS "-fno-math-errno")
target_compile_definitions(arcloop_core PUBLIC ARCLOOP_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# ---- the Zenoh bus on an embedded CPython (used by the daemon and its tests) --------
add_library(arcloop_bus STATIC ${ARCLOOP_BUS_SOURCES})
target_link_libraries(arcloop_bus PUBLIC arcloop_core pybind11::embed)
target_compile_options(arcloop_bus PRIVATE ${ARCLOOP_WARNINGS})
# The venv whose python the embedded interpreter starts from (overridable at run time
# by ARCLOOP_PYTHON); see cpp/src/bus/embedded_python.cpp.
target_compile_definitions(arcloop_bus PRIVATE ARCLOOP_DEFAULT_PYTHON="${Python_EXECUTABLE}")

# ---- daemon -----------------------------------------------------------------------
file(GLOB ARCLOOP_DAEMON_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/cpp/src/daemon/*.cpp)
list(FILTER ARCLOOP_DAEMON_SOURCES EXCLUDE REGEX ".*/main\\.cpp$")
add_library(arcloop_daemon_lib STATIC ${ARCLOOP_DAEMON_SOURCES})
# PUBLIC: the genicam tests and benchmark drive Aravis's fake camera through the same library.
target_link_libraries(arcloop_daemon_lib PUBLIC arcloop_bus PkgConfig::ARAVIS)
target_compile_options(arcloop_daemon_lib PRIVATE ${ARCLOOP_WARNINGS})
add_executable(arcloopd cpp/src/daemon/main.cpp)
target_link_libraries(arcloopd PRIVATE arcloop_daemon_lib)
target_compile_options(arcloopd PRIVATE ${ARCLOOP_WARNINGS})

# ---- Python extension arcloop.core -------------------------------------------------
# Built straight into the package directory so the editable install finds it.
file(GLOB ARCLOOP_PY_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/cpp/src/python/*.cpp)
pybind11_add_module(core MODULE ${ARCLOOP_PY_SOURCES})
target_link_libraries(core PRIVATE arcloop_core)
target_compile_options(core PRIVATE ${ARCLOOP_WARNINGS})
set_target_properties(core PROPERTIES
  LIBRARY_OUTPUT_DIRECTORY ${PROJECT_SOURCE_DIR}/python/supervisor/arcloop)

# ---- tests ------------------------------------------------------------------------
if(ARCLOOP_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
  # One executable per area (cpp/tests/<area>/), one test file per header.
  file(GLOB ARCLOOP_TEST_AREAS LIST_DIRECTORIES true ${PROJECT_SOURCE_DIR}/cpp/tests/*)
  foreach(area_dir ${ARCLOOP_TEST_AREAS})
    if(IS_DIRECTORY ${area_dir})
      get_filename_component(area ${area_dir} NAME)
      file(GLOB area_sources CONFIGURE_DEPENDS ${area_dir}/*_test.cpp)
      if(area_sources)
        add_executable(test_${area} ${area_sources})
        target_link_libraries(test_${area} PRIVATE arcloop_daemon_lib GTest::gtest_main)
        target_compile_options(test_${area} PRIVATE ${ARCLOOP_WARNINGS})
        target_compile_definitions(test_${area} PRIVATE
          ARCLOOP_TEST_DATA_DIR="${PROJECT_SOURCE_DIR}/fixtures"
          ARCLOOP_PYTHON_EXECUTABLE="${Python_EXECUTABLE}"
          ARCLOOPD_PATH="$<TARGET_FILE:arcloopd>")
        add_dependencies(test_${area} arcloopd)
        gtest_discover_tests(test_${area} DISCOVERY_TIMEOUT 30
          PROPERTIES ENVIRONMENT "PYTHONDONTWRITEBYTECODE=1")
      endif()
    endif()
  endforeach()
endif()

# ---- benchmarks -------------------------------------------------------------------
if(ARCLOOP_BUILD_BENCH)
  find_package(benchmark QUIET)
  file(GLOB ARCLOOP_BENCH_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/bench/*_bench.cpp)
  foreach(src ${ARCLOOP_BENCH_SOURCES})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE arcloop_daemon_lib)
    if(benchmark_FOUND)
      target_link_libraries(${name} PRIVATE benchmark::benchmark)
    endif()
    target_compile_options(${name} PRIVATE ${ARCLOOP_WARNINGS})
    target_compile_definitions(${name} PRIVATE
      ARCLOOP_PYTHON_EXECUTABLE="${Python_EXECUTABLE}")
  endforeach()
  if(TARGET genicam_frame_bench)
    # It measures on the tests' cell scene (cpp/tests/support/cell_scene.h), which reports through GoogleTest.
    find_package(GTest REQUIRED)
    target_link_libraries(genicam_frame_bench PRIVATE GTest::gtest)
  endif()
endif()

# ---- twin GigE Vision camera: arcloop-gv-camera (helper HD's block) -----------------
# The twin's IR camera as a GigE Vision camera on loopback: Aravis's fake GigE Vision camera
# answers GVCP, arcloop streams the twin's frames (docs/twin.md "The GigE Vision camera").
# Aravis 0.8 through pkg-config: the daemon's PkgConfig::ARAVIS above, found here if it is not.
if(NOT TARGET PkgConfig::ARAVIS)
  find_package(PkgConfig REQUIRED)
  pkg_check_modules(ARAVIS REQUIRED IMPORTED_TARGET aravis-0.8)
endif()
file(GLOB ARCLOOP_TWIN_CAMERA_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/cpp/src/twin_camera/*.cpp)
list(FILTER ARCLOOP_TWIN_CAMERA_SOURCES EXCLUDE REGEX ".*/gv_camera_main\\.cpp$")
add_library(arcloop_twin_camera STATIC ${ARCLOOP_TWIN_CAMERA_SOURCES})
target_link_libraries(arcloop_twin_camera PUBLIC arcloop_core PRIVATE PkgConfig::ARAVIS)
target_compile_options(arcloop_twin_camera PRIVATE ${ARCLOOP_WARNINGS})
add_executable(arcloop-gv-camera cpp/src/twin_camera/gv_camera_main.cpp)
target_link_libraries(arcloop-gv-camera PRIVATE arcloop_twin_camera)
target_compile_options(arcloop-gv-camera PRIVATE ${ARCLOOP_WARNINGS})
if(TARGET test_twin_camera)
  # cpp/tests/twin_camera/: reads the camera back with Aravis's own client (ArvCamera).
  target_link_libraries(test_twin_camera PRIVATE arcloop_twin_camera PkgConfig::ARAVIS)
  target_compile_definitions(test_twin_camera PRIVATE ARCLOOP_GV_CAMERA_PATH="$<TARGET_FILE:arcloop-gv-camera>")
  add_dependencies(test_twin_camera arcloop-gv-camera)
endif()
# ---- end of the twin GigE Vision camera block ----------------------------------------
