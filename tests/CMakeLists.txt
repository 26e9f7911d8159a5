# One executable per *_test.cpp, named after its path (tests/replay/table_test.cpp ->
# replay_table_test); every test case is registered with ctest.
include(GoogleTest)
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
    POLYAK_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}")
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
