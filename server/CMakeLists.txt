# The gRPC server: generated API code (don_proto), services + job queue (don_server), the
# don_server executable, and its loopback integration tests (server_test).
#
# Hooked into the top-level build by one line there: add_subdirectory(server).

find_package(Protobuf REQUIRED)
find_package(gRPC CONFIG REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(prometheus-cpp CONFIG REQUIRED)  # Debian prometheus-cpp-dev: server/metrics.cc
# libpq (Debian libpq-dev): the shared PostgreSQL job store, server/postgres_job_store.cc only.
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBPQ REQUIRED IMPORTED_TARGET libpq)

# don_training and don_model (LibTorch) serve the training, model and descriptor services;
# don_grasp the grasping service; don_fusion the scene processing job; don_calib calibration.
foreach(dep don_robot don_sim_robot don_sim don_scene don_training don_model don_grasp don_fusion don_calib)
  if(NOT TARGET ${dep})
    message(STATUS "server: ${dep} is not built yet; skipping the server")
    return()
  endif()
endforeach()

# Generated C++ from proto/don/v1/*.proto ------------------------------------------------
# Output mirrors the source tree under ${CMAKE_BINARY_DIR}/generated, so code includes
# "proto/don/v1/robot.pb.h" / "proto/don/v1/robot.grpc.pb.h".
set(DON_PROTO_ROOT ${CMAKE_SOURCE_DIR})
set(DON_PROTO_OUT ${CMAKE_BINARY_DIR}/generated)
file(GLOB DON_PROTO_FILES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/proto/don/v1/*.proto)
get_target_property(DON_GRPC_CPP_PLUGIN gRPC::grpc_cpp_plugin LOCATION)

# Generates <name>.pb.{h,cc} and <name>.grpc.pb.{h,cc} for each .proto under `root`; returns the
# .cc files in `out_sources` and the headers in `<out_sources>_HEADERS`.
function(don_generate_grpc out_sources root)
  set(generated)
  set(headers)
  foreach(proto ${ARGN})
    file(RELATIVE_PATH relative ${root} ${proto})
    string(REGEX REPLACE "\\.proto$" "" stem ${relative})
    set(outputs ${DON_PROTO_OUT}/${stem}.pb.cc ${DON_PROTO_OUT}/${stem}.pb.h
                ${DON_PROTO_OUT}/${stem}.grpc.pb.cc ${DON_PROTO_OUT}/${stem}.grpc.pb.h)
    add_custom_command(
      OUTPUT ${outputs}
      COMMAND ${CMAKE_COMMAND} -E make_directory ${DON_PROTO_OUT}
      COMMAND protobuf::protoc
              --proto_path=${root} --proto_path=${Protobuf_INCLUDE_DIRS}
              --cpp_out=${DON_PROTO_OUT} --grpc_out=${DON_PROTO_OUT}
              --plugin=protoc-gen-grpc=${DON_GRPC_CPP_PLUGIN}
              ${proto}
      DEPENDS ${proto} protobuf::protoc gRPC::grpc_cpp_plugin
      COMMENT "protoc ${relative}"
      VERBATIM)
    list(APPEND generated ${DON_PROTO_OUT}/${stem}.pb.cc ${DON_PROTO_OUT}/${stem}.grpc.pb.cc)
    list(APPEND headers ${DON_PROTO_OUT}/${stem}.pb.h ${DON_PROTO_OUT}/${stem}.grpc.pb.h)
  endforeach()
  set(${out_sources} ${generated} PARENT_SCOPE)
  set(${out_sources}_HEADERS ${headers} PARENT_SCOPE)
endfunction()

don_generate_grpc(DON_PROTO_SOURCES ${DON_PROTO_ROOT} ${DON_PROTO_FILES})
add_library(don_proto STATIC ${DON_PROTO_SOURCES})
target_include_directories(don_proto PUBLIC ${DON_PROTO_OUT})
target_link_libraries(don_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)

# Server library ---------------------------------------------------------------------------
file(GLOB DON_SERVER_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/server/*.cc)
list(REMOVE_ITEM DON_SERVER_SOURCES ${CMAKE_SOURCE_DIR}/server/main.cc)
list(REMOVE_ITEM DON_SERVER_SOURCES ${CMAKE_SOURCE_DIR}/server/robot_bridge_main.cc)
add_library(don_server STATIC ${DON_SERVER_SOURCES})
target_link_libraries(don_server
  PUBLIC don_proto don_sim_robot don_robot don_sim don_scene don_training don_model don_grasp don_fusion
         don_calib
         ${DON_ABSL} gRPC::grpc++
         gRPC::grpc++_reflection
  PRIVATE SQLite::SQLite3 Threads::Threads yaml-cpp prometheus-cpp::core PkgConfig::LIBPQ)

# The executable is `don_server` on disk; its target is don_server_main (the library already
# has the name don_server).
if(EXISTS ${CMAKE_SOURCE_DIR}/server/main.cc)
  add_executable(don_server_main ${CMAKE_SOURCE_DIR}/server/main.cc)
  set_target_properties(don_server_main PROPERTIES OUTPUT_NAME don_server)
  target_link_libraries(don_server_main PRIVATE don_server)
endif()

# don_robot_bridge: the simulated robot served over the RobotBridge protocol (the reference
# bridge; tests run it as a separate process behind don_server --robot=bridge:HOST:PORT).
add_executable(don_robot_bridge ${CMAKE_SOURCE_DIR}/server/robot_bridge_main.cc)
target_link_libraries(don_robot_bridge PRIVATE don_server)

# Tests ------------------------------------------------------------------------------------
file(GLOB DON_SERVER_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/tests/server/*_test.cc)
# The shared job queue's and registry's tests start a real PostgreSQL server: their own executable
# (server_postgres_test), so that they build and run without the rest of the server tests.
set(DON_SERVER_POSTGRES_TEST ${CMAKE_SOURCE_DIR}/tests/server/postgres_job_store_test.cc
                             ${CMAKE_SOURCE_DIR}/tests/server/postgres_registry_test.cc
                             ${CMAKE_SOURCE_DIR}/tests/server/postgres_training_test.cc)
list(REMOVE_ITEM DON_SERVER_TEST_SOURCES ${DON_SERVER_POSTGRES_TEST})
if(TARGET don_server_main)
  add_executable(server_postgres_test ${DON_SERVER_POSTGRES_TEST})
  target_link_libraries(server_postgres_test PRIVATE don_server GTest::gtest don_gtest_main)
  # postgres_training_test.cc runs don_server processes on the shared queue.
  target_compile_definitions(server_postgres_test PRIVATE
    DON_SERVER_PATH="$<TARGET_FILE:don_server_main>")
  add_dependencies(server_postgres_test don_server_main)
  gtest_discover_tests(server_postgres_test PROPERTIES LABELS "server;postgres"
                       DISCOVERY_MODE PRE_TEST DISCOVERY_TIMEOUT 60)
endif()
if(DON_SERVER_TEST_SOURCES AND TARGET don_server_main)
  # The standard health and reflection protocols, for client-side checks (Debian ships no
  # generated headers for them; package grpc-proto has the .proto files).
  set(DON_GRPC_PROTO_ROOT /usr/share/grpc-proto)
  # Reflection: headers only; its message and stub code is already in libgrpc++_reflection
  # (compiling it again would register the descriptors twice).
  set(test_proto_sources)
  if(EXISTS ${DON_GRPC_PROTO_ROOT}/grpc/health/v1/health.proto AND
     EXISTS ${DON_GRPC_PROTO_ROOT}/grpc/reflection/v1alpha/reflection.proto)
    don_generate_grpc(test_proto_sources ${DON_GRPC_PROTO_ROOT}
                      ${DON_GRPC_PROTO_ROOT}/grpc/health/v1/health.proto)
    don_generate_grpc(reflection_sources ${DON_GRPC_PROTO_ROOT}
                      ${DON_GRPC_PROTO_ROOT}/grpc/reflection/v1alpha/reflection.proto)
    list(APPEND test_proto_sources ${reflection_sources_HEADERS})
  endif()
  add_executable(server_test ${DON_SERVER_TEST_SOURCES} ${test_proto_sources})
  target_link_libraries(server_test PRIVATE don_server SQLite::SQLite3
                        GTest::gtest GTest::gmock don_gtest_main)
  target_compile_definitions(server_test PRIVATE
    DON_SERVER_PATH="$<TARGET_FILE:don_server_main>"
    DON_ROBOT_BRIDGE_PATH="$<TARGET_FILE:don_robot_bridge>"
    $<$<BOOL:${test_proto_sources}>:DON_HAVE_HEALTH_PROTO=1>)
  add_dependencies(server_test don_server_main don_robot_bridge)
  gtest_discover_tests(server_test PROPERTIES LABELS server DISCOVERY_MODE PRE_TEST
                       DISCOVERY_TIMEOUT 60)
endif()
