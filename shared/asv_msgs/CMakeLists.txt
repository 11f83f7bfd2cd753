cmake_minimum_required(VERSION 3.8)
project(asv_msgs)

find_package(ament_cmake REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(rosidl_default_generators REQUIRED)

# One file per message type of the asv logs (docs/log-format.md). asv-recorder embeds these
# files verbatim as the MCAP schemas: edit a field here and in recorder/src/format.rs together.
rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/VesselState.msg"
  "msg/ThrustCommand.msg"
  "msg/Reference.msg"
  "msg/Event.msg"
  "msg/LoopStats.msg"
  "msg/Status.msg"
  "msg/OperatorAudit.msg"
  DEPENDENCIES builtin_interfaces
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
