# The Python client test (issue 7): Python stubs of proto/don/v1 and of gRPC's health and
# reflection protocols generated at build time with protoc + grpc_python_plugin (Debian
# protobuf-compiler-grpc), run by Debian's /usr/bin/python3 (python3-grpcio, python3-protobuf,
# python3-numpy) against a real don_server on a loopback port.
#
# Hooked into the top-level build by one line there: add_subdirectory(tests/python).

find_program(DON_GRPC_PYTHON_PLUGIN grpc_python_plugin)
set(DON_SYSTEM_PYTHON /usr/bin/python3)
set(DON_GRPC_PROTO_ROOT /usr/share/grpc-proto)
if(NOT TARGET don_server_main OR NOT DON_GRPC_PYTHON_PLUGIN OR NOT EXISTS ${DON_SYSTEM_PYTHON}
   OR NOT EXISTS ${DON_GRPC_PROTO_ROOT}/grpc/health/v1/health.proto)
  message(STATUS "tests/python: needs don_server, grpc_python_plugin, /usr/bin/python3 and "
                 "grpc-proto; skipping the Python client test")
  return()
endif()

# Stubs under ${DON_PYTHON_OUT}: proto/don/v1/*_pb2.py, *_pb2_grpc.py (imported as
# proto.don.v1.X_pb2, namespace packages) and grpc_standard/{health,reflection}_pb2*.py. The
# standard protos are copied under another folder first: generated where their own paths put
# them (grpc/health/v1/) they would shadow the installed `grpc` package.
set(DON_PYTHON_OUT ${CMAKE_BINARY_DIR}/python)
set(standard_root ${CMAKE_CURRENT_BINARY_DIR}/standard_protos)
file(GLOB don_protos CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/proto/don/v1/*.proto)
set(outputs)
foreach(proto ${don_protos})
  get_filename_component(stem ${proto} NAME_WE)
  list(APPEND outputs ${DON_PYTHON_OUT}/proto/don/v1/${stem}_pb2.py
                      ${DON_PYTHON_OUT}/proto/don/v1/${stem}_pb2_grpc.py)
endforeach()
foreach(stem health reflection)
  list(APPEND outputs ${DON_PYTHON_OUT}/grpc_standard/${stem}_pb2.py
                      ${DON_PYTHON_OUT}/grpc_standard/${stem}_pb2_grpc.py)
endforeach()
add_custom_command(
  OUTPUT ${outputs}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${DON_PYTHON_OUT} ${standard_root}/grpc_standard
  COMMAND ${CMAKE_COMMAND} -E copy ${DON_GRPC_PROTO_ROOT}/grpc/health/v1/health.proto
          ${standard_root}/grpc_standard/health.proto
  COMMAND ${CMAKE_COMMAND} -E copy ${DON_GRPC_PROTO_ROOT}/grpc/reflection/v1alpha/reflection.proto
          ${standard_root}/grpc_standard/reflection.proto
  COMMAND protobuf::protoc --proto_path=${CMAKE_SOURCE_DIR} --proto_path=${Protobuf_INCLUDE_DIRS}
          --python_out=${DON_PYTHON_OUT} --grpc_python_out=${DON_PYTHON_OUT}
          --plugin=protoc-gen-grpc_python=${DON_GRPC_PYTHON_PLUGIN} ${don_protos}
  COMMAND protobuf::protoc --proto_path=${standard_root}
          --python_out=${DON_PYTHON_OUT} --grpc_python_out=${DON_PYTHON_OUT}
          --plugin=protoc-gen-grpc_python=${DON_GRPC_PYTHON_PLUGIN}
          ${standard_root}/grpc_standard/health.proto
          ${standard_root}/grpc_standard/reflection.proto
  DEPENDS ${don_protos} protobuf::protoc
  COMMENT "protoc --grpc_python_out: Python stubs in ${DON_PYTHON_OUT}"
  VERBATIM)
add_custom_target(don_python_stubs ALL DEPENDS ${outputs})

add_executable(make_test_data ${CMAKE_CURRENT_SOURCE_DIR}/make_test_data.cc)
target_link_libraries(make_test_data PRIVATE don_server)

add_test(NAME python_client_test
         COMMAND ${DON_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/client_test.py
                 --server=$<TARGET_FILE:don_server_main>
                 --make-test-data=$<TARGET_FILE:make_test_data>
                 --stubs=${DON_PYTHON_OUT})
set_tests_properties(python_client_test PROPERTIES LABELS "server;python" TIMEOUT 900)
