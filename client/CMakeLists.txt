# donctl: the command-line client for every RPC of proto/don/v1 (built from don_proto and
# core/scene only: no LibTorch, so it starts in milliseconds), and its tests (client_test).
#
# Hooked into the top-level build by one line there: add_subdirectory(client).

if(NOT TARGET don_proto)
  message(STATUS "client: don_proto is not built (the server subdirectory was skipped); skipping donctl")
  return()
endif()

find_package(Protobuf REQUIRED)
find_package(gRPC CONFIG REQUIRED)

file(GLOB DON_CLIENT_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/client/*.cc)
list(REMOVE_ITEM DON_CLIENT_SOURCES ${CMAKE_SOURCE_DIR}/client/main.cc)
add_library(don_client STATIC ${DON_CLIENT_SOURCES})
# don_scene (no LibTorch): `scenes import` reads scene folders with core's reader.
target_link_libraries(don_client PUBLIC don_proto gRPC::grpc++ ${DON_ABSL}
                      opencv_core opencv_imgproc opencv_imgcodecs
                      PRIVATE don_scene)

add_executable(donctl ${CMAKE_SOURCE_DIR}/client/main.cc)
target_link_libraries(donctl PRIVATE don_client)

# Tests, labelled `client`: client_library_test (the pieces that need no server; links no
# LibTorch, so each test process starts fast) and client_test (donctl run as a subprocess
# against a real don_server process).
if(EXISTS ${CMAKE_SOURCE_DIR}/tests/client/client_library_test.cc)
  add_executable(client_library_test ${CMAKE_SOURCE_DIR}/tests/client/client_library_test.cc)
  target_link_libraries(client_library_test PRIVATE don_client
                        GTest::gtest GTest::gmock don_gtest_main)
  gtest_discover_tests(client_library_test PROPERTIES LABELS client DISCOVERY_MODE PRE_TEST
                       DISCOVERY_TIMEOUT 60)
endif()
if(EXISTS ${CMAKE_SOURCE_DIR}/tests/client/donctl_test.cc AND TARGET don_server_main AND
   TARGET don_server)
  add_executable(client_test ${CMAKE_SOURCE_DIR}/tests/client/donctl_test.cc)
  # don_server: the test writes processed scenes into the data directory before the server
  # starts (tests/server/training_fixture.h), as the server tests do.
  target_link_libraries(client_test PRIVATE don_client don_server
                        GTest::gtest GTest::gmock don_gtest_main)
  target_compile_definitions(client_test PRIVATE
    DON_SERVER_PATH="$<TARGET_FILE:don_server_main>"
    DONCTL_PATH="$<TARGET_FILE:donctl>")
  add_dependencies(client_test don_server_main donctl)
  gtest_discover_tests(client_test PROPERTIES LABELS client DISCOVERY_MODE PRE_TEST
                       DISCOVERY_TIMEOUT 60)
endif()

# readme_examples (label `client`): every `donctl` example line of README.md run against a
# small don_server of this build (tests/client/readme_examples_test.sh; 2-3 minutes).
if(EXISTS ${CMAKE_SOURCE_DIR}/tests/client/readme_examples_test.sh AND TARGET don_server_main)
  add_test(NAME readme_examples
           COMMAND ${CMAKE_SOURCE_DIR}/tests/client/readme_examples_test.sh ${CMAKE_BINARY_DIR})
  set_tests_properties(readme_examples PROPERTIES LABELS client TIMEOUT 900)
endif()

# demo_smoke (label `demo`): scripts/demo.sh at tiny settings against this build's don_server,
# donctl and don (tests/demo/demo_smoke_test.sh; 2-4 minutes, more on a loaded machine).
if(EXISTS ${CMAKE_SOURCE_DIR}/tests/demo/demo_smoke_test.sh AND TARGET don_server_main AND
   TARGET don)
  add_test(NAME demo_smoke
           COMMAND ${CMAKE_SOURCE_DIR}/tests/demo/demo_smoke_test.sh ${CMAKE_BINARY_DIR})
  set_tests_properties(demo_smoke PROPERTIES LABELS demo TIMEOUT 900)
endif()
