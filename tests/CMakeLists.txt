find_package(GTest REQUIRED)
include(GoogleTest)

# Data the tests own, and the shared real data (tests that need it skip when it is absent).
set(STATIONREG_TEST_DATA ${CMAKE_CURRENT_SOURCE_DIR}/data)
get_filename_component(STATIONREG_SHARED_DATA ${PROJECT_SOURCE_DIR}/../shared/data ABSOLUTE)

function(stationreg_add_tests dir label)
  file(GLOB test_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/*_test.cpp)
  foreach(src ${test_sources})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src} ${CMAKE_CURRENT_SOURCE_DIR}/test_support.cpp)
    target_link_libraries(${name} PRIVATE stationreg_core GTest::gtest GTest::gtest_main ${ARGN})
    target_compile_definitions(${name} PRIVATE
      STATIONREG_TEST_DATA="${STATIONREG_TEST_DATA}"
      STATIONREG_SHARED_DATA="${STATIONREG_SHARED_DATA}"
      STATIONREG_BINARY="$<TARGET_FILE:stationreg>"
      STATIONREG_PEERS="${PROJECT_BINARY_DIR}/peers")
    set(extra_properties)
    if(name STREQUAL "packaging_test")
      # Both package tests run cpack in the same build tree.
      set(extra_properties RESOURCE_LOCK cpack)
    endif()
    gtest_discover_tests(${name} PROPERTIES LABELS ${label} ${extra_properties} DISCOVERY_TIMEOUT 60)
  endforeach()
endfunction()

stationreg_add_tests(core core)
# Files of real scanner sizes (several GB on disk); they skip when the disk has no room.
stationreg_add_tests(large large)
if(STATIONREG_BUILD_UI)
  stationreg_add_tests(ui ui stationreg_ui)
endif()

if(STATIONREG_BUILD_BENCHMARKS)
  file(GLOB bench_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench/*.cpp)
  foreach(src ${bench_sources})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE stationreg_core nlohmann_json::nlohmann_json)
    if(name MATCHES "_pcl$")
      # Benchmarks that run a PCL peer side by side.
      find_package(PCL 1.12 REQUIRED COMPONENTS common io filters segmentation sample_consensus search kdtree features)
      target_include_directories(${name} PRIVATE ${PCL_INCLUDE_DIRS})
      target_link_libraries(${name} PRIVATE ${PCL_COMMON_LIBRARIES} ${PCL_IO_LIBRARIES} ${PCL_FILTERS_LIBRARIES}
        ${PCL_SEGMENTATION_LIBRARIES} ${PCL_SAMPLE_CONSENSUS_LIBRARIES} ${PCL_SEARCH_LIBRARIES}
        ${PCL_KDTREE_LIBRARIES} ${PCL_FEATURES_LIBRARIES})
    endif()
    set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bench)
  endforeach()
endif()

# The sources' format (.clang-format), over the files git tracks; skipped without clang-format.
add_test(NAME format_check COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/check_format.sh ${PROJECT_SOURCE_DIR})
set_tests_properties(format_check PROPERTIES LABELS format SKIP_RETURN_CODE 77)

# The module map over the includes (core/CMakeLists.txt lists each module's allowed modules).
add_test(NAME module_includes COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR}
  "-DMODULE_MAP=${STATIONREG_MODULE_MAP}" -P ${CMAKE_CURRENT_SOURCE_DIR}/check_module_includes.cmake)
set_tests_properties(module_includes PROPERTIES LABELS core)

# packaging/slurm/register.sh on a single-node Slurm cluster the test starts and stops itself (as root;
# skipped with a message where it cannot).
add_test(NAME slurm_register
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/slurm/slurm_register_test.sh $<TARGET_FILE:stationreg> ${PROJECT_SOURCE_DIR})
set_tests_properties(slurm_register PROPERTIES SKIP_RETURN_CODE 77 LABELS "core;slurm" TIMEOUT 1800
  RESOURCE_LOCK slurm)
