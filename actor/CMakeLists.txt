# actor/: environments, exploration noise, the actor loop, rollouts.
file(GLOB_RECURSE polyak_actor_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(FILTER polyak_actor_sources EXCLUDE REGEX ".*/main\\.cpp$")
add_library(polyak_actor STATIC ${polyak_actor_sources})
find_package(PNG REQUIRED)
# giflib ships no CMake config; CMake's FindGIF module finds it (Debian: libgif-dev).
find_package(GIF 5 REQUIRED)
target_link_libraries(polyak_actor PUBLIC polyak_replay polyak_common box2d::box2d PNG::PNG GIF::GIF)
add_executable(polyak-actor main.cpp)
target_link_libraries(polyak-actor PRIVATE polyak_actor)
