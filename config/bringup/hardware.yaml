# evlc-bringup --backend hardware: the rover's nodes on real devices. Ports and calibration
# files differ per rover: set them in config/robots/robot<n>.yaml. A step_clock (one per
# fleet) is started with robot 1 unless --no-step-clock.
usb_cam:
  ros__parameters:
    backend: v4l2
    video_device: /dev/video0
    frame_id: 'robot{robot}/camera'
landmark:
  ros__parameters: {}
event_publisher:
  ros__parameters:
    backend: metavision
    frame_id: 'robot{robot}/event_camera'
decoder:
  ros__parameters:
    base_period_us: '{base_period_us}'
led_communication_node:
  ros__parameters:
    robot_id: '{robot}'
    mode: '{mode}'
    port: /dev/ttyUSB0
    base_period_us: '{base_period_us}'
turntable:
  ros__parameters:
    backend: serial
    port: /dev/ttyUSB1
integration_msg_node:
  ros__parameters:
    robot_id: '{robot}'
    mode: '{mode}'
policypi:
  ros__parameters:
    robot_id: '{robot}'
    mode: '{mode}'
