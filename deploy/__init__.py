"""Deploy stack: binary messages, Zenoh transport, the 50 Hz deploy node, its safety state machine,
the Pinocchio posture estimator, MCAP logging and replay.

Nothing here imports torch or warp: the node runs the exported ONNX policy with onnxruntime.
Importing this package is cheap; submodules pull in what they need.
"""
