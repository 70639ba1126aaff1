"""The device side of vista-edge: cameras, onnxruntime sessions, the live loop, pose outputs.

Never imports torch.
"""
