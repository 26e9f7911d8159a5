# common/: what every role shares (nn, bus, config, logging, rng, metrics).
file(GLOB_RECURSE polyak_common_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(polyak_common STATIC ${polyak_common_sources})
target_include_directories(polyak_common PUBLIC ${PROJECT_SOURCE_DIR})
find_package(PkgConfig REQUIRED)
pkg_check_modules(ZSTD REQUIRED IMPORTED_TARGET libzstd)  # frame_compression.cpp
target_link_libraries(polyak_common PUBLIC polyak_proto Eigen3::Eigen cppzmq spdlog::spdlog
                      tomlplusplus::tomlplusplus Threads::Threads PRIVATE PkgConfig::ZSTD)
# NumPy's streams round like NumPy's C (no fused multiply-add in uniform's low + range * u).
set_source_files_properties(numpy_random.cpp PROPERTIES COMPILE_OPTIONS -ffp-contract=off)
