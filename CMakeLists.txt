cmake_minimum_required(VERSION 3.18)
project(dense_object_nets CXX C)

# Build type and toolchain --------------------------------------------------------------
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "" FORCE)
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
# No -march=native: it changes Eigen's alignment from how Debian built PCL, Ceres and Open3D.
find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
  set(CMAKE_C_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
endif()

# Dependencies (Debian 12 packages, installed by scripts/setup.sh) -----------------------
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(yaml-cpp REQUIRED)
find_package(absl REQUIRED)
find_package(embree 3 REQUIRED)
find_package(assimp REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBZIP REQUIRED IMPORTED_TARGET libzip)
find_package(Threads REQUIRED)
find_package(GTest REQUIRED)
# Heavy libraries: linked PRIVATE into the one module that needs each (slow to compile).
find_package(Torch REQUIRED)          # core/model, core/training
find_package(Open3D REQUIRED)         # core/fusion
find_package(PCL 1.13 REQUIRED COMPONENTS common sample_consensus segmentation kdtree features filters surface)
find_package(Ceres REQUIRED)          # core/calib, core/grasp
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs calib3d features2d)
find_package(benchmark REQUIRED)

include_directories(${CMAKE_SOURCE_DIR})

# One static library per core module: core/<module>/*.cc -> don_<module>.
# Sources are globbed so that adding a file to a module needs no CMake edit.
function(don_module name)
  cmake_parse_arguments(ARG "" "" "PUBLIC_DEPS;PRIVATE_DEPS" ${ARGN})
  file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/core/${name}/*.cc)
  if(NOT sources)
    message(STATUS "core/${name} has no sources yet; skipping don_${name}")
    return()
  endif()
  foreach(dep ${ARG_PUBLIC_DEPS} ${ARG_PRIVATE_DEPS})
    if(dep MATCHES "^don_" AND NOT TARGET ${dep})
      message(STATUS "core/${name}: ${dep} is not built yet; skipping don_${name}")
      return()
    endif()
  endforeach()
  add_library(don_${name} STATIC ${sources})
  target_link_libraries(don_${name} PUBLIC ${ARG_PUBLIC_DEPS} PRIVATE ${ARG_PRIVATE_DEPS})
endfunction()

set(DON_ABSL absl::status absl::statusor absl::strings absl::str_format)

don_module(common PUBLIC_DEPS ${DON_ABSL} Threads::Threads ${CMAKE_DL_LIBS})
don_module(geometry PUBLIC_DEPS don_common Eigen3::Eigen)
don_module(scene PUBLIC_DEPS don_geometry ${OpenCV_LIBS} PRIVATE_DEPS yaml-cpp)
don_module(sim PUBLIC_DEPS don_geometry don_scene ${OpenCV_LIBS} Threads::Threads
           PRIVATE_DEPS embree assimp::assimp PkgConfig::LIBZIP yaml-cpp)
# robot: the Robot interface, scans and scan trajectories (no simulator); sim_robot: the
# simulated robot, simulated collection and grasp trials, which need the simulator.
don_module(robot PUBLIC_DEPS don_geometry don_scene)
don_module(fusion PUBLIC_DEPS don_scene don_geometry ${OpenCV_LIBS}
           PRIVATE_DEPS Open3D::Open3D embree ${PCL_LIBRARIES})
if(TARGET don_fusion)
  # PCL's include paths only where PCL is used.
  target_include_directories(don_fusion SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
  target_compile_definitions(don_fusion PRIVATE ${PCL_DEFINITIONS})
endif()
don_module(model PUBLIC_DEPS don_geometry don_scene ${OpenCV_LIBS} PRIVATE_DEPS ${TORCH_LIBRARIES} yaml-cpp)
don_module(training PUBLIC_DEPS don_scene don_geometry don_model ${OpenCV_LIBS}
           PRIVATE_DEPS ${TORCH_LIBRARIES})
don_module(eval PUBLIC_DEPS don_model don_scene ${OpenCV_LIBS} PRIVATE_DEPS don_sim yaml-cpp)
don_module(grasp PUBLIC_DEPS don_geometry don_robot don_model ${OpenCV_LIBS}
           PRIVATE_DEPS Ceres::ceres ${PCL_LIBRARIES} yaml-cpp)
if(TARGET don_grasp)
  target_include_directories(don_grasp SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
  target_compile_definitions(don_grasp PRIVATE ${PCL_DEFINITIONS})
endif()
don_module(calib PUBLIC_DEPS don_geometry don_robot ${OpenCV_LIBS} PRIVATE_DEPS Ceres::ceres)
don_module(sim_robot PUBLIC_DEPS don_robot don_sim don_grasp)

# Command-line tool ----------------------------------------------------------------------
file(GLOB DON_TOOL_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/tools/*.cc)
if(DON_TOOL_SOURCES)
  add_executable(don ${DON_TOOL_SOURCES})
  target_link_libraries(don PRIVATE don_sim_robot don_robot don_sim don_scene don_training don_eval
                        $<TARGET_NAME_IF_EXISTS:don_fusion> don_grasp yaml-cpp)
endif()

# Tests: one GoogleTest executable per module (each process pays ~1 s of library loading),
# labelled with the module name so that `ctest -L sim` runs one module.
enable_testing()
include(GoogleTest)
# The tests' main (instead of GTest::gtest_main): a test not run because its suite's
# SetUpTestSuite failed reads as failed, not as skipped (tests/support/gtest_main.cc).
add_library(don_gtest_main STATIC ${CMAKE_SOURCE_DIR}/tests/support/gtest_main.cc)
target_link_libraries(don_gtest_main PUBLIC GTest::gtest)
add_executable(setup_failure_probe ${CMAKE_SOURCE_DIR}/tests/support/setup_failure_probe.cc)
target_link_libraries(setup_failure_probe PRIVATE don_gtest_main)
add_test(NAME test_main_setup_failure
         COMMAND ${CMAKE_SOURCE_DIR}/tests/support/test_main_setup_failure_test.sh
                 $<TARGET_FILE:setup_failure_probe>)
set_tests_properties(test_main_setup_failure PROPERTIES LABELS common TIMEOUT 60)
function(don_test_module name)
  file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/tests/${name}/*_test.cc)
  if(NOT sources)
    return()
  endif()
  foreach(dep ${ARGN})
    if(dep MATCHES "^don_" AND NOT TARGET ${dep})
      message(STATUS "tests/${name}: ${dep} not built yet; skipping")
      return()
    endif()
  endforeach()
  add_executable(${name}_test ${sources})
  target_link_libraries(${name}_test PRIVATE ${ARGN} GTest::gtest GTest::gmock don_gtest_main)
  target_compile_definitions(${name}_test PRIVATE
    DON_SHARED_DATA_DIR="${CMAKE_SOURCE_DIR}/../shared/data"
    DON_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
    $<$<TARGET_EXISTS:don>:DON_TOOL_PATH="$<TARGET_FILE:don>">)
  gtest_discover_tests(${name}_test PROPERTIES LABELS ${name} DISCOVERY_MODE PRE_TEST
                       DISCOVERY_TIMEOUT 60)
endfunction()

don_test_module(common don_common)
don_test_module(geometry don_geometry)
don_test_module(scene don_scene)
don_test_module(sim don_sim)
don_test_module(robot don_robot don_sim_robot)
don_test_module(tools don_scene)
don_test_module(fusion don_fusion don_robot don_sim_robot)
don_test_module(model don_model ${TORCH_LIBRARIES})
don_test_module(training don_training don_robot don_sim_robot ${TORCH_LIBRARIES})
don_test_module(eval don_eval don_robot don_sim_robot)
don_test_module(grasp don_grasp don_robot don_sim_robot)
don_test_module(calib don_calib don_robot don_fusion don_sim_robot)

# function_lengths (label `style`): no function in core/, server/ or tools/ is over 150 lines,
# brace to brace (scripts/function_lengths.py lists any; issue 27).
if(EXISTS /usr/bin/python3)
  add_test(NAME function_lengths COMMAND /usr/bin/python3
           ${CMAKE_SOURCE_DIR}/scripts/function_lengths.py
           ${CMAKE_SOURCE_DIR}/core ${CMAKE_SOURCE_DIR}/server ${CMAKE_SOURCE_DIR}/tools)
  set_tests_properties(function_lengths PROPERTIES LABELS style TIMEOUT 60)
endif()

# Benchmarks -----------------------------------------------------------------------------
file(GLOB DON_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/bench/*_bench.cc)
foreach(src ${DON_BENCH_SOURCES})
  get_filename_component(bench_name ${src} NAME_WE)
  add_executable(${bench_name} ${src})
  target_link_libraries(${bench_name} PRIVATE don_sim_robot don_robot don_sim benchmark::benchmark)
  # Absolute, so benches find their reference scripts from any build (ccache's CCACHE_BASEDIR
  # makes __FILE__ relative).
  target_compile_definitions(${bench_name} PRIVATE DON_BENCH_DIR="${CMAKE_SOURCE_DIR}/bench")
endforeach()
# Benchmarks of the heavier modules.
if(TARGET model_bench AND TARGET don_model)
  target_link_libraries(model_bench PRIVATE don_model ${TORCH_LIBRARIES})
endif()
if(TARGET loss_bench AND TARGET don_training)
  target_link_libraries(loss_bench PRIVATE don_training don_model ${TORCH_LIBRARIES})
elseif(TARGET loss_bench)
  set_target_properties(loss_bench PROPERTIES EXCLUDE_FROM_ALL TRUE)
endif()
if(TARGET fusion_bench AND TARGET don_fusion)
  target_link_libraries(fusion_bench PRIVATE don_fusion)
endif()
if(TARGET calibration_fusion_bench AND TARGET don_fusion AND TARGET don_calib)
  target_link_libraries(calibration_fusion_bench PRIVATE don_calib don_fusion)
elseif(TARGET calibration_fusion_bench)
  set_target_properties(calibration_fusion_bench PROPERTIES EXCLUDE_FROM_ALL TRUE)
endif()
# gRPC server, client and protos.
if(EXISTS ${CMAKE_SOURCE_DIR}/server/CMakeLists.txt)
  add_subdirectory(server)
endif()
# donctl (needs don_proto from the server subdirectory; skips itself without it) and its tests.
if(EXISTS ${CMAKE_SOURCE_DIR}/client/CMakeLists.txt)
  add_subdirectory(client)
endif()
# The server benchmarks drive a real don_server through the generated client.
foreach(server_bench server_load_bench oversize_request_bench grasp_scenarios_bench
        shared_queue_bench server_data_parallel_bench)
  if(TARGET ${server_bench})
    if(TARGET don_server_main)
      target_link_libraries(${server_bench} PRIVATE don_server)
      target_compile_definitions(${server_bench} PRIVATE
                                 DON_SERVER_PATH="$<TARGET_FILE:don_server_main>")
      add_dependencies(${server_bench} don_server_main)
    else()
      set_target_properties(${server_bench} PROPERTIES EXCLUDE_FROM_ALL TRUE)
    endif()
  endif()
endforeach()
# The grasp scenarios bench also runs the tool path (`don grasp`) beside the server's.
if(TARGET grasp_scenarios_bench AND TARGET don)
  target_compile_definitions(grasp_scenarios_bench PRIVATE DON_TOOL_PATH="$<TARGET_FILE:don>")
  add_dependencies(grasp_scenarios_bench don)
endif()
# The Python client test (stubs from protoc + grpc_python_plugin) and its test-data helper.
if(EXISTS ${CMAKE_SOURCE_DIR}/tests/python/CMakeLists.txt)
  add_subdirectory(tests/python)
endif()
