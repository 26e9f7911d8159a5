# One executable per *_test.cpp, named after its path (tests/replay/table_test.cpp ->
# replay_table_test); every test case is registered with ctest.
include(GoogleTest)
# Debian's interpreter, because python3-onnx and python3-numpy install there (a python3
# earlier in PATH, e.g. pyenv's, does not see them): learner_onnx_check and the NumPy oracle
# of tests/common/numpy_random_test.cpp.
set(POLYAK_PYTHON3 /usr/bin/python3 CACHE FILEPATH "Python with python3-onnx and python3-numpy, for the tests' oracles")
file(GLOB_RECURSE polyak_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
foreach(src ${polyak_tests})
  file(RELATIVE_PATH rel ${CMAKE_CURRENT_SOURCE_DIR} ${src})
  string(REGEX REPLACE "\\.cpp$" "" name ${rel})
  string(REPLACE "/" "_" name ${name})
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE polyak_deploy GTest::gtest GTest::gmock GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE
    POLYAK_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data"
    POLYAK_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    POLYAK_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}"
    POLYAK_PYTHON3="${POLYAK_PYTHON3}")
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
  # Label = top folder (actor, replay, learner, common, proto, integration, fault).
  # Integration and fault tests start whole runs of processes: they run alone, so timings
  # stay honest.
  string(REGEX MATCH "^[^/]+" label ${rel})
  if(label STREQUAL "integration" OR label STREQUAL "fault")
    set(extra RUN_SERIAL TRUE TIMEOUT 120)
  else()
    set(extra TIMEOUT 60)
  endif()
  gtest_discover_tests(${name} TEST_PREFIX "${name}." DISCOVERY_MODE PRE_TEST WORKING_DIRECTORY ${PROJECT_SOURCE_DIR}
                       PROPERTIES LABELS ${label} ${extra})
endforeach()
add_subdirectory(bench)

# A Slurm cluster of three nodes on this host (tests/slurm/local_cluster.sh), label slurm:
# skipped, saying why, where it cannot run (not root, Slurm not installed).
add_test(NAME slurm_local_cluster COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/slurm/local_cluster_test.sh)
set_tests_properties(slurm_local_cluster PROPERTIES LABELS slurm SKIP_RETURN_CODE 77 RUN_SERIAL TRUE TIMEOUT 120)
# `polyak slurm` on that cluster: a Pendulum run with its actors on two other nodes solves and
# leaves a normal run directory; one with an actor and a shard SIGKILLed, then scancel and
# --resume, finishes, solves and loses no acknowledged transition (ledger_audit).
add_executable(slurm_ledger_audit slurm/ledger_audit.cpp)
target_link_libraries(slurm_ledger_audit PRIVATE polyak_deploy)
set_target_properties(slurm_ledger_audit PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
add_test(NAME slurm_training COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/slurm/polyak_slurm_test.sh $<TARGET_FILE:polyak>
                                     $<TARGET_FILE:slurm_ledger_audit>)
set_tests_properties(slurm_training PROPERTIES LABELS slurm SKIP_RETURN_CODE 77 RUN_SERIAL TRUE TIMEOUT 600)

# The ONNX export (learner/onnx_export.h) checked by an independent implementation: a
# Python script parses the model with the onnx package and evaluates it in NumPy against
# the C++ policy's actions; without the package the test fails.
add_executable(learner_onnx_export_sample learner/onnx_export_sample.cpp)
target_link_libraries(learner_onnx_export_sample PRIVATE polyak_deploy)
set_target_properties(learner_onnx_export_sample PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
add_test(NAME learner_onnx_check
         COMMAND ${POLYAK_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/learner/check_onnx.py
                 $<TARGET_FILE:learner_onnx_export_sample> $<TARGET_FILE:polyak>)
set_tests_properties(learner_onnx_check PROPERTIES LABELS learner TIMEOUT 60)

# The floors (deploy/docs/architecture.md): no include climbs, actor and learner never
# include each other, and the replay server links no environment code (Box2D, libpng, giflib).
add_test(NAME layering_check
         COMMAND ${POLYAK_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/layering/check_layers.py ${PROJECT_SOURCE_DIR}
                 $<TARGET_FILE:polyak-replay>)
set_tests_properties(layering_check PROPERTIES LABELS layering TIMEOUT 60)

# No production function longer than 80 lines (opening to closing brace), found by a small
# brace-matching scanner in the script; a pure data table may be allowed there, with why.
add_test(NAME layering_function_length
         COMMAND ${POLYAK_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/layering/check_function_length.py ${PROJECT_SOURCE_DIR})
set_tests_properties(layering_function_length PROPERTIES LABELS layering TIMEOUT 60)

# Hosts apart for real (tests/netns/netns_test.sh, label netns): a user-space link with
# latency and loss between network namespaces, and a stranger on it.
foreach(tool wire stranger)
  add_executable(netns_${tool} netns/${tool}.cpp)
  target_link_libraries(netns_${tool} PRIVATE polyak_deploy)
  set_target_properties(netns_${tool} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
endforeach()
add_test(NAME netns_apart COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/netns/netns_test.sh $<TARGET_FILE:polyak> $<TARGET_FILE:netns_wire>
                                  $<TARGET_FILE:netns_stranger> $<TARGET_FILE:slurm_ledger_audit>)
set_tests_properties(netns_apart PROPERTIES LABELS netns SKIP_RETURN_CODE 77 RUN_SERIAL TRUE TIMEOUT 600)

# The soak's hostile neighbour (tests/soak/soak.sh --hostile): not a test by itself.
add_executable(soak_hostile_client soak/hostile_client.cpp)
target_link_libraries(soak_hostile_client PRIVATE polyak_deploy)
set_target_properties(soak_hostile_client PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
