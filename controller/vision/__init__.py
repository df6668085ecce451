"""Vision: colour segmentation of the goal and the ball (OpenCV)."""
