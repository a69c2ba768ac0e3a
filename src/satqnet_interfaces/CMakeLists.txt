cmake_minimum_required(VERSION 3.16)
project(satqnet_interfaces NONE)

# Built from the ROS 2 Jazzy PyPI wheels (see README "Interfaces"); on a full
# ROS 2 install the same file builds as usual. The build needs the venv root
# on AMENT_PREFIX_PATH and CMAKE_PREFIX_PATH (the Makefile's build recipe
# exports both).
enable_language(C CXX)
if(NOT CMAKE_CXX_STANDARD)
  set(CMAKE_CXX_STANDARD 17)
endif()

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
# rosidl pulls these in for services and actions: found here so that their
# targets exist for the include-directory fix below.
find_package(service_msgs REQUIRED)
find_package(action_msgs REQUIRED)
find_package(unique_identifier_msgs REQUIRED)
find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module NumPy)

# The wheels' exported <pkg>::<pkg>__rosidl_generator_py targets name the
# include directories of the machine they were built on (/opt/python/...),
# and CMake refuses a target whose include directory does not exist. Replace
# those entries with this interpreter's Python and NumPy headers. Nothing
# outside the build tree is touched.
set(_satqnet_python_includes ${Python3_INCLUDE_DIRS} ${Python3_NumPy_INCLUDE_DIRS})
foreach(_dep builtin_interfaces std_msgs service_msgs action_msgs unique_identifier_msgs)
  set(_target "${_dep}::${_dep}__rosidl_generator_py")
  if(NOT TARGET ${_target})
    continue()
  endif()
  get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
  if(NOT _dirs)
    set(_dirs "")
  endif()
  set(_kept "")
  set(_dropped FALSE)
  foreach(_dir IN LISTS _dirs)
    if(_dir MATCHES "^/opt/python/" AND NOT EXISTS "${_dir}")
      set(_dropped TRUE)
    else()
      list(APPEND _kept "${_dir}")
    endif()
  endforeach()
  if(_dropped)
    list(APPEND _kept ${_satqnet_python_includes})
    list(REMOVE_DUPLICATES _kept)
    set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
  endif()
endforeach()

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/City.msg"
  "msg/Cities.msg"
  "msg/CityComponents.msg"
  "msg/Forecast.msg"
  "msg/Metrics.msg"
  "msg/PairPath.msg"
  "msg/WaitStatus.msg"
  "msg/Waits.msg"
  "srv/GetPath.srv"
  "srv/QueryWait.srv"
  "action/AwaitConnectivity.action"
  DEPENDENCIES builtin_interfaces std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
