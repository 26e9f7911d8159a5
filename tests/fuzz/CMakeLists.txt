# libFuzzer targets, one per decoder of untrusted bytes (tests/fuzz/<name>_fuzz.cpp), built
# by the fuzz preset (clang with -fsanitize=fuzzer-no-link,address,undefined everywhere).
# Each runs as a ctest for POLYAK_FUZZ_SECONDS from its seed corpus; a crash, a sanitizer
# report or a leak fails it and leaves the input in the build directory.
set(POLYAK_FUZZ_SECONDS 20 CACHE STRING "seconds each fuzz target runs under ctest")
file(GLOB polyak_fuzzers CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_fuzz.cpp)
foreach(src ${polyak_fuzzers})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE polyak_learner polyak_replay polyak_actor polyak_common)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  target_compile_definitions(${name} PRIVATE POLYAK_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  set(work ${CMAKE_CURRENT_BINARY_DIR}/${name}.corpus)
  # Seeds: valid inputs to start from (libFuzzer adds what it finds to `work`, not to them).
  set(seeds "")
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/seeds/${name})
    set(seeds ${CMAKE_CURRENT_SOURCE_DIR}/seeds/${name})
  endif()
  if(name STREQUAL "config_fuzz")
    set(seeds ${PROJECT_SOURCE_DIR}/deploy/configs)
  endif()
  add_test(NAME fuzz.${name}
           COMMAND ${CMAKE_COMMAND} -E env ASAN_OPTIONS=detect_leaks=1 UBSAN_OPTIONS=halt_on_error=1
                   $<TARGET_FILE:${name}> -seed=1 -max_total_time=${POLYAK_FUZZ_SECONDS} -rss_limit_mb=2048
                   -timeout=10 -print_final_stats=1 -artifact_prefix=${CMAKE_CURRENT_BINARY_DIR}/${name}- ${work} ${seeds}
           WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
  set_tests_properties(fuzz.${name} PROPERTIES LABELS fuzz TIMEOUT 300)
  file(MAKE_DIRECTORY ${work})
endforeach()
