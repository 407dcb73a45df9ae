"""Bringing up and measuring the whole decoding graph (used by run_pipeline.py). ROS glue lives in monitor.py."""
