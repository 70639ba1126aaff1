"""The ONNX layer: which onnxruntime build is installed, execution providers, sessions, the frontend."""
