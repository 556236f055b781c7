"""Take what moim made out of moim: joint trajectories (CSV, ROS 2 YAML) checked against the robot's limits, and policies as ONNX (``moim export``)."""
