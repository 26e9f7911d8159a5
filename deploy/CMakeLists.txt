# deploy/: the `polyak` launcher and command line.
file(GLOB_RECURSE polyak_deploy_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(FILTER polyak_deploy_sources EXCLUDE REGEX ".*/main\\.cpp$")
add_library(polyak_deploy STATIC ${polyak_deploy_sources})
target_link_libraries(polyak_deploy PUBLIC polyak_learner polyak_actor polyak_replay polyak_common CLI11::CLI11)
add_executable(polyak main.cpp)
# The code version `polyak train` records in each run directory (version.txt).
add_custom_target(polyak_version
                  COMMAND ${CMAKE_COMMAND} -DSRC=${CMAKE_SOURCE_DIR} -DOUT=${CMAKE_CURRENT_BINARY_DIR}/polyak_version.h
                          -P ${CMAKE_CURRENT_SOURCE_DIR}/version.cmake
                  BYPRODUCTS ${CMAKE_CURRENT_BINARY_DIR}/polyak_version.h)
add_dependencies(polyak polyak_version)
target_include_directories(polyak PRIVATE ${CMAKE_CURRENT_BINARY_DIR})
target_link_libraries(polyak PRIVATE polyak_deploy)
target_compile_definitions(polyak PRIVATE POLYAK_ZOO_DIR="${CMAKE_SOURCE_DIR}/deploy/configs")
