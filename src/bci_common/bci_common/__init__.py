"""ROS glue shared by every node of the graph."""
