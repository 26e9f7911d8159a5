# Writes OUT (a header defining POLYAK_VERSION, from `git describe` of SRC) only when the
# version changed, so that a build after a commit records the new one without rebuilding
# everything. Run at every build by the polyak_version target (deploy/CMakeLists.txt).
execute_process(COMMAND git describe --always --dirty --tags
                WORKING_DIRECTORY "${SRC}" OUTPUT_VARIABLE version OUTPUT_STRIP_TRAILING_WHITESPACE
                RESULT_VARIABLE failed ERROR_QUIET)
if(failed OR version STREQUAL "")
  set(version "unknown (not built from a git checkout)")
endif()
set(text "#define POLYAK_VERSION \"${version}\"\n")
if(EXISTS "${OUT}")
  file(READ "${OUT}" old)
endif()
if(NOT old STREQUAL text)
  file(WRITE "${OUT}" "${text}")
endif()
