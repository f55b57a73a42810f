# Robot 2: what differs from the other robots (overrides config/bringup/<backend>.yaml).
# On a rover set its serial ports and calibration files here, e.g.
#   led_communication_node: {ros__parameters: {port: /dev/serial/by-id/usb-M5Stack-...}}
#   usb_cam: {ros__parameters: {camera_info_url: file:///home/rover/rgb_robot2.yaml}}
{}
