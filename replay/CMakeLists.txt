# replay/: table, rate limiter, shard server and its clients.
file(GLOB_RECURSE polyak_replay_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(FILTER polyak_replay_sources EXCLUDE REGEX ".*/main\\.cpp$")
add_library(polyak_replay STATIC ${polyak_replay_sources})
target_link_libraries(polyak_replay PUBLIC polyak_common)
add_executable(polyak-replay main.cpp)
# The shard reads the environment registry for the transition dimensions.
target_link_libraries(polyak-replay PRIVATE polyak_replay polyak_actor)
