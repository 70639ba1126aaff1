"""The export stage: the STA network in PyTorch, ONNX export and verification.

The only package of vista-edge that imports torch.
"""
