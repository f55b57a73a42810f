# evlc-bringup --backend sim: parameters of every robot's nodes (ROS 2 params-file format,
# keyed by node name). {robot} is the robot's number, {device_dir} the world's pty folder,
# {mode}, {seed}, {base_period_us} and {use_sim_time} come from the command line.
# config/robots/robot<n>.yaml overrides per robot.
/**:
  ros__parameters:
    use_sim_time: '{use_sim_time}'
usb_cam:
  ros__parameters:
    backend: sim
    sim_robot: '{robot}'
    # 320 x 240 (0.25 deg/px, the env resolves 0.89 deg): a third of 640 x 480's render and
    # detection time, 98.3 % instead of 98.9 % landmark agreement with the env (docs/world.md)
    image_width: 320
    image_height: 240
    frame_id: 'robot{robot}/camera'
    camera_name: 'robot{robot}_rgb'
landmark:
  ros__parameters:
    hfov_deg: 80.0
    image_reliable: true
event_publisher:
  ros__parameters:
    backend: sim
    sim_robot: '{robot}'
    # Packets of 40 ms: in lockstep a window (29.6 ms at p = 100 us) is one packet and its time
    # mark, not fifteen (each costs ~1 ms at both ends); the records are the same as with 10 or
    # 20 ms. Real time simulates 5 ms slices, which caps a packet at a slice anyway.
    event_message_time_threshold: 0.04
    frame_id: 'robot{robot}/event_camera'
decoder:
  ros__parameters:
    events_reliable: true
    base_period_us: '{base_period_us}'
    debug_image_rate_hz: 0.0
    # Progress only at the window ends (the event_publisher's time marks) and with frames: the
    # consumers wait for nothing else, and each vlc/frames message wakes two nodes.
    progress_period_ms: 0.0
led_communication_node:
  ros__parameters:
    robot_id: '{robot}'
    mode: '{mode}'
    port: '{device_dir}/robot{robot}/m5stick'
    base_period_us: '{base_period_us}'
    free_run_after_s: 0.0  # the world's /step drives every frame
turntable:
  ros__parameters:
    backend: serial
    # Periodic joint states only for a watcher: the step's own state is published on settling,
    # and each periodic one costs a servo query and three wake-ups (real time; lockstep has none).
    rate_hz: 2.0
    port: '{device_dir}/robot{robot}/servo'
integration_msg_node:
  ros__parameters:
    robot_id: '{robot}'
    mode: '{mode}'
    seed: '{seed}'
policypi:
  ros__parameters:
    robot_id: '{robot}'
    mode: '{mode}'
