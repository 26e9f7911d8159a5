# actor/envs + actor/render: the environment library, a leaf of its own (nothing of the
# actor loop). Its spec registry is a library apart that links nothing at all, so the
# replay shards and the config read spaces without Box2D, libpng or giflib.
add_library(polyak_env_specs STATIC envs/spec.cpp envs/wrappers_spec.cpp)
target_include_directories(polyak_env_specs PUBLIC ${PROJECT_SOURCE_DIR})

file(GLOB polyak_env_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/envs/*.cpp
     ${CMAKE_CURRENT_SOURCE_DIR}/render/*.cpp)
list(REMOVE_ITEM polyak_env_sources ${CMAKE_CURRENT_SOURCE_DIR}/envs/spec.cpp ${CMAKE_CURRENT_SOURCE_DIR}/envs/wrappers_spec.cpp)
add_library(polyak_envs STATIC ${polyak_env_sources})
find_package(PNG REQUIRED)
# giflib ships no CMake config; CMake's FindGIF module finds it (Debian: libgif-dev).
find_package(GIF 5 REQUIRED)
target_link_libraries(polyak_envs PUBLIC polyak_env_specs polyak_common box2d::box2d PNG::PNG GIF::GIF)
# The environment ports round as Gymnasium's Python does: a product, then a sum, never a fused
# multiply-add (BipedalWalker's terrain, 0.8 * velocity + 0.01 * sign(...), is then Gymnasium's
# bit for bit: tests/actor/envs/bipedal_walker_test.cpp). Box2D itself is Debian's library.
# CarRacing's view and pygame_surface.cpp follow pygame's C, which x86-64 builds never fuse.
set_source_files_properties(${CMAKE_CURRENT_SOURCE_DIR}/envs/pendulum.cpp
                            ${CMAKE_CURRENT_SOURCE_DIR}/envs/mountain_car_continuous.cpp
                            ${CMAKE_CURRENT_SOURCE_DIR}/envs/lunar_lander.cpp
                            ${CMAKE_CURRENT_SOURCE_DIR}/envs/bipedal_walker.cpp
                            ${CMAKE_CURRENT_SOURCE_DIR}/envs/car_dynamics.cpp
                            ${CMAKE_CURRENT_SOURCE_DIR}/envs/car_racing.cpp
                            ${CMAKE_CURRENT_SOURCE_DIR}/envs/car_racing_track.cpp
                            ${CMAKE_CURRENT_SOURCE_DIR}/envs/car_racing_view.cpp
                            ${CMAKE_CURRENT_SOURCE_DIR}/render/pygame_surface.cpp
                            PROPERTIES COMPILE_OPTIONS -ffp-contract=off)

# actor/: the actor loop (exploration, n-step, the replay writer's user, weights intake).
file(GLOB polyak_actor_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(FILTER polyak_actor_sources EXCLUDE REGEX ".*/main\\.cpp$")
add_library(polyak_actor STATIC ${polyak_actor_sources})
target_link_libraries(polyak_actor PUBLIC polyak_envs polyak_replay polyak_common)
add_executable(polyak-actor main.cpp)
target_link_libraries(polyak-actor PRIVATE polyak_actor)
