"""ROS-free data layer shared by the decoder and the copilot: reader, stand-in, preprocessing, windows."""
