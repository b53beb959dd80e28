"""ROS 2 over zenoh without a ROS install: rmw_zenoh's keys, liveliness tokens and attachments
(`rmw_zenoh`), the inputs parsed from CDR (`inputs`), what the runtime publishes to any sink
(`outputs`) and the bridge that the loop publishes through (`bridge`). The messages themselves
come from `sli.drivers.ros2_messages` (the recordings use them too). docs/ros2.md says what a
ROS 2 user runs to see the robot."""
