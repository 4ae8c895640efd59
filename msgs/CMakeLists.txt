cmake_minimum_required(VERSION 3.16)
project(lapcam_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/DirectionCommand.msg"
  "msg/ToolObservation.msg"
  "msg/ViewQuality.msg"
  "msg/ControllerStatus.msg"
  "msg/CleaningState.msg"
  "msg/SimTruth.msg"
  "msg/Instrument.msg"
  "msg/InstrumentArray.msg"
  DEPENDENCIES std_msgs geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

# The wheels' exported *__rosidl_generator_py targets name include directories of
# the machine that built them. Point them at this interpreter's Python and NumPy.
if(DEFINED LAPCAM_PY_INCLUDES)
  foreach(_pkg std_msgs geometry_msgs builtin_interfaces)
    if(TARGET ${_pkg}::${_pkg}__rosidl_generator_py)
      set_target_properties(${_pkg}::${_pkg}__rosidl_generator_py PROPERTIES
        INTERFACE_INCLUDE_DIRECTORIES "${LAPCAM_PY_INCLUDES}")
    endif()
  endforeach()
endif()
