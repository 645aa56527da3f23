"""The Foxglove view, without ROS: a Foxglove WebSocket server carrying ROS 2 CDR messages with
their ros2msg schemas (``server``), playback of a bag on it with play, pause, seek and speed
(``bag``), and the layout that shows the observer (``layout``). The live view's ROS side is
apo_ros/ros/viewer.py; the command is ``apo_ros view`` (docs/view.md)."""
