cmake_minimum_required(VERSION 3.8)
project(parerr_msgs)  # C and C++: rosidl compiles typesupport libraries

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(action_msgs REQUIRED)  # goal ids and statuses of the actions

# Actions: long, preemptable work with feedback (one file per line; keep the list sorted).
set(parerr_action_files
  "action/CheckPath.action"
  "action/ComputeErrorMap.action"
)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ErrorMap.msg"
  "msg/ErrorMapRequest.msg"
  "msg/PoseError.msg"
  "srv/ComputeErrorMap.srv"
  "srv/ComputePoseErrors.srv"
  ${parerr_action_files}
  DEPENDENCIES std_msgs builtin_interfaces action_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
