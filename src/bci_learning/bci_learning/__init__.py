"""ROS-free learning stack: the decoder networks and ridge, training, checkpoints and their inference runtime, metrics and timing baselines, experiments, the Ray grid and result tables."""
