cmake_minimum_required(VERSION 3.16)
project(magbrake_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

set(msg_files
  "msg/ActuatorCommand.msg"
  "msg/CircuitState.msg"
  "msg/ClockStatus.msg"
  "msg/InstrumentReadings.msg"
  "msg/MagneticState.msg"
  "msg/PadState.msg"
  "msg/SolverStats.msg"
  "msg/StepDone.msg"
  "msg/SupplyCommand.msg"
  "msg/Tick.msg"
)
set(srv_files
  "srv/Step.srv"
)

rosidl_generate_interfaces(${PROJECT_NAME}
  ${msg_files}
  ${srv_files}
  DEPENDENCIES std_msgs
)

# Workaround for the ros-* PyPI wheels: their exported *__rosidl_generator_py targets carry the
# include directories of the wheels' build container (/opt/python/...), which do not exist here
# and make CMake refuse the imported targets. Replace them with this machine's Python and NumPy
# include directories. A regular ROS 2 install has no such entries, so this is a no-op there.
find_package(Python3 COMPONENTS Interpreter Development.Module NumPy)
if(Python3_FOUND)
  get_property(_magbrake_imported DIRECTORY PROPERTY IMPORTED_TARGETS)
  foreach(_target IN LISTS _magbrake_imported)
    get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
    if(_dirs)
      set(_fixed "")
      set(_changed FALSE)
      foreach(_dir IN LISTS _dirs)
        if(_dir MATCHES "^/opt/python/")
          set(_changed TRUE)
          list(APPEND _fixed ${Python3_INCLUDE_DIRS} ${Python3_NumPy_INCLUDE_DIRS})
        else()
          list(APPEND _fixed "${_dir}")
        endif()
      endforeach()
      if(_changed)
        list(REMOVE_DUPLICATES _fixed)
        set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_fixed}")
      endif()
    endif()
  endforeach()
endif()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
