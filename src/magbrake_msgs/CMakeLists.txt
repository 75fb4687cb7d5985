cmake_minimum_required(VERSION 3.16)
project(magbrake_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)

set(msg_files
  "msg/ActuatorCommand.msg"
  "msg/CircuitState.msg"
  "msg/ClockStatus.msg"
  "msg/InstrumentReadings.msg"
  "msg/MagneticState.msg"
  "msg/PadState.msg"
  "msg/SequenceStatus.msg"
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
  DEPENDENCIES builtin_interfaces std_msgs
)

# Workaround for a defect of the ros-* PyPI wheels (no-op on a regular ROS 2 install).
include("${CMAKE_CURRENT_SOURCE_DIR}/cmake/fix_wheel_include_dirs.cmake")
magbrake_fix_wheel_include_dirs()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
