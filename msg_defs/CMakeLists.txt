cmake_minimum_required(VERSION 3.8)
project(parerr_msgs)  # C and C++: rosidl compiles typesupport libraries

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ErrorMap.msg"
  "msg/ErrorMapRequest.msg"
  "msg/PoseError.msg"
  "srv/ComputeErrorMap.srv"
  "srv/ComputePoseErrors.srv"
  DEPENDENCIES std_msgs builtin_interfaces
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
