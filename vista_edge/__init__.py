"""vista-edge core: what the export stage and the robot runtime share, and the SLAM itself.

NumPy / SciPy / OpenCV only — never torch (the robot has none).
"""

__version__ = "0.1.0"
