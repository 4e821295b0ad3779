parerr:
  ros__parameters:
    robot: paper-3prr
    method: auto
    edge_points: 21
    pose_topic: commanded_pose
    pose_type: PoseStamped
    mcap_path: ""
    map_resolution: 0.005
    qos_depth: 100
