# evlc-bringup --backend replay --bag PATH: a recorded run (evlc-demo's bag) replayed with its
# /clock and /step; the perception and decision nodes run on it with use_sim_time.
/**:
  ros__parameters:
    use_sim_time: true
landmark:
  ros__parameters: {}
decoder:
  ros__parameters:
    base_period_us: '{base_period_us}'
integration_msg_node:
  ros__parameters:
    robot_id: '{robot}'
    mode: '{mode}'
    seed: '{seed}'
policypi:
  ros__parameters:
    robot_id: '{robot}'
    mode: '{mode}'
