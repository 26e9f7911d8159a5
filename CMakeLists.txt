cmake_minimum_required(VERSION 3.25)
# C is needed: Debian's Cap'n Proto CMake config checks for libatomic with the C compiler.
project(polyak VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

# -march=native makes the Eigen updates 3-4x faster on this machine (measured, see
# ARCHITECTURE.md). Never -ffast-math: it changes results and breaks reproducibility.
option(POLYAK_NATIVE "Optimise for the CPU of the building machine (-march=native)" ON)
if(POLYAK_NATIVE)
  add_compile_options(-march=native)
endif()
add_compile_options(-Wall -Wextra -Wno-unused-parameter)
# GCC 12.2 warns falsely about Eigen under AVX-512 (GCC bug 105593, fixed in 12.3) and
# about std::string copies (-Wrestrict, GCC bug 105329).
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 12.3)
  add_compile_options(-Wno-maybe-uninitialized -Wno-restrict)
endif()
# Eigen must never spawn threads: the learner owns one pinned core.
add_compile_definitions(EIGEN_DONT_PARALLELIZE)

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(cppzmq REQUIRED)
find_package(CapnProto REQUIRED)
find_package(box2d REQUIRED)
find_package(spdlog REQUIRED)
find_package(tomlplusplus REQUIRED)
find_package(CLI11 REQUIRED)
find_package(Threads REQUIRED)

add_subdirectory(proto)
add_subdirectory(common)
add_subdirectory(actor)
add_subdirectory(replay)
add_subdirectory(learner)
add_subdirectory(deploy)

include(CTest)
# The fuzz preset (clang, libFuzzer, ASan + UBSan) builds only the fuzz targets.
option(POLYAK_FUZZ "Build the libFuzzer targets of tests/fuzz (needs clang)" OFF)
if(POLYAK_FUZZ)
  add_subdirectory(tests/fuzz)
elseif(BUILD_TESTING)
  find_package(GTest REQUIRED)
  find_package(benchmark REQUIRED)
  add_subdirectory(tests)
endif()
