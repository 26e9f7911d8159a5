# replay/: table, selectors, rate limiter, checkpointing, the shard server and its clients.
# It reads environment specs (dimensions) and links no environment.
file(GLOB_RECURSE polyak_replay_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(FILTER polyak_replay_sources EXCLUDE REGEX ".*/main\\.cpp$")
add_library(polyak_replay STATIC ${polyak_replay_sources})
target_link_libraries(polyak_replay PUBLIC polyak_common polyak_env_specs)
add_executable(polyak-replay main.cpp)
target_link_libraries(polyak-replay PRIVATE polyak_replay)
