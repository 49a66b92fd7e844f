# The method, with no GUI dependency: one static library per module folder (sources picked up per folder),
# each linked to the modules it may use and to no other (ARCHITECTURE.md's module map). An include running
# back up the map fails the build: stationreg_check_<module> links each module whole with only its allowed
# modules (an upward call is an undefined reference), and the test module_includes names any include of a
# module outside them. stationreg_core is all of them, for the application, the window and the tests.
set(STATIONREG_MODULES common geometry sensor station io features registration pipeline sim)
# Allowed modules of each module (closed under their own allowed modules).
set(STATIONREG_MODULE_DEPS_common "")
set(STATIONREG_MODULE_DEPS_geometry common)
set(STATIONREG_MODULE_DEPS_sensor common geometry)
set(STATIONREG_MODULE_DEPS_station common geometry sensor)
set(STATIONREG_MODULE_DEPS_io common geometry sensor station)
set(STATIONREG_MODULE_DEPS_features common)
set(STATIONREG_MODULE_DEPS_registration common geometry sensor station features)
set(STATIONREG_MODULE_DEPS_pipeline common geometry sensor station io features registration)
set(STATIONREG_MODULE_DEPS_sim common geometry sensor station)

# PCL is used only in files named *_pcl.cpp (its headers are slow to compile).
find_package(PCL 1.12 REQUIRED COMPONENTS common io)
# /usr/include as an explicit include folder breaks the C++ headers' #include_next.
set(CORE_PCL_INCLUDE_DIRS ${PCL_INCLUDE_DIRS})
list(REMOVE_ITEM CORE_PCL_INCLUDE_DIRS /usr/include)
# E57's XML section.
find_package(pugixml REQUIRED)

add_library(stationreg_core INTERFACE)
foreach(module ${STATIONREG_MODULES})
  file(GLOB_RECURSE module_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/*.cpp)
  set(target stationreg_${module})
  add_library(${target} STATIC ${module_sources})
  target_include_directories(${target} PUBLIC ${PROJECT_SOURCE_DIR})
  target_link_libraries(${target}
    PUBLIC Eigen3::Eigen ${OpenCV_LIBS} Threads::Threads
    PRIVATE nlohmann_json::nlohmann_json)
  foreach(dep ${STATIONREG_MODULE_DEPS_${module}})
    target_link_libraries(${target} PUBLIC stationreg_${dep})
  endforeach()
  target_compile_definitions(${target} PUBLIC STATIONREG_VERSION="${PROJECT_VERSION}")
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wno-unused-parameter)
  file(GLOB_RECURSE module_pcl_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/*_pcl.cpp)
  if(module_pcl_sources)
    set_source_files_properties(${module_pcl_sources} PROPERTIES INCLUDE_DIRECTORIES "${CORE_PCL_INCLUDE_DIRS}")
    target_link_libraries(${target} PRIVATE ${PCL_COMMON_LIBRARIES} ${PCL_IO_LIBRARIES})
  endif()
  target_link_libraries(stationreg_core INTERFACE ${target})
endforeach()
target_link_libraries(stationreg_io PRIVATE pugixml::pugixml)
# The core sources' id (cmake/source_id.cmake), read by the preparation cache's keys only.
file(GLOB_RECURSE core_id_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp ${CMAKE_CURRENT_SOURCE_DIR}/*.h)
set(core_id_list ${CMAKE_CURRENT_BINARY_DIR}/generated/core_sources.txt)
set(core_id_header ${CMAKE_CURRENT_BINARY_DIR}/generated/core_source_id.h)
list(JOIN core_id_sources "\n" core_id_lines)
file(CONFIGURE OUTPUT ${core_id_list} CONTENT "${core_id_lines}\n")
add_custom_command(OUTPUT ${core_id_header}
  COMMAND ${CMAKE_COMMAND} -DLIST=${core_id_list} -DROOT=${PROJECT_SOURCE_DIR} -DOUT=${core_id_header}
          -P ${PROJECT_SOURCE_DIR}/cmake/source_id.cmake
  DEPENDS ${core_id_sources} ${core_id_list} ${PROJECT_SOURCE_DIR}/cmake/source_id.cmake
  COMMENT "Core source id")
target_sources(stationreg_pipeline PRIVATE ${core_id_header})
set_source_files_properties(${CMAKE_CURRENT_SOURCE_DIR}/pipeline/station_cache.cpp
  PROPERTIES INCLUDE_DIRECTORIES ${CMAKE_CURRENT_BINARY_DIR}/generated OBJECT_DEPENDS ${core_id_header})
# The pose graph's solver (used in core/pipeline/pose_graph.cpp only; no Ceres header in a public one).
find_package(Ceres REQUIRED)
target_link_libraries(stationreg_pipeline PRIVATE Ceres::ceres)
target_link_options(stationreg_core INTERFACE -Wl,--as-needed)

# The module map, enforced: each module linked whole (every object file, used or not) against its allowed
# modules only.
option(STATIONREG_CHECK_MODULES "Link each core module alone with its allowed modules" ON)
if(STATIONREG_CHECK_MODULES)
  foreach(module ${STATIONREG_MODULES})
    add_executable(stationreg_check_${module} ${CMAKE_CURRENT_SOURCE_DIR}/module_check.cpp)
    target_link_libraries(stationreg_check_${module} PRIVATE "$<LINK_LIBRARY:WHOLE_ARCHIVE,stationreg_${module}>")
    set_target_properties(stationreg_check_${module} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/module_check)
  endforeach()
endif()

# For the test module_includes (tests/CMakeLists.txt): "module:dep,dep|module:...".
set(module_map "")
foreach(module ${STATIONREG_MODULES})
  string(REPLACE ";" "," deps "${STATIONREG_MODULE_DEPS_${module}}")
  string(APPEND module_map "${module}:${deps}|")
endforeach()
set(STATIONREG_MODULE_MAP "${module_map}" PARENT_SCOPE)
