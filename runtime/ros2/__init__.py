"""ROS 2 over zenoh without a ROS install: rmw_zenoh's keys, liveliness tokens and attachments
(`rmw_zenoh`), CDR messages through rosbags (`types`, `messages`), and the bridge that the loop
publishes through (`bridge`). docs/ros2.md says what a ROS 2 user runs to see the robot."""
