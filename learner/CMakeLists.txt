# learner/: update rules (TD3, DDPG, D4PG), the learner loop, evaluation, checkpoints.
file(GLOB_RECURSE polyak_learner_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(FILTER polyak_learner_sources EXCLUDE REGEX ".*/main\\.cpp$")
add_library(polyak_learner STATIC ${polyak_learner_sources})
target_link_libraries(polyak_learner PUBLIC polyak_envs polyak_replay polyak_common)
add_executable(polyak-learner main.cpp)
target_link_libraries(polyak-learner PRIVATE polyak_learner)
