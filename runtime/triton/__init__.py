"""Remote inference on NVIDIA Triton: the server-side stateful frontend, the robot-side client, the model repository.

`protocol` and `stateful` need NumPy only (they are copied into a generated model repository);
`client` needs `tritonclient`; `serve` needs PyTriton. Nothing here is imported at CLI parse time.
"""
