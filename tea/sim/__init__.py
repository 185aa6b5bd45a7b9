"""Closed-loop evaluation in the synthetic world (``mode=closed_loop``).

A2A is open loop: the agent's actions never move the camera. Here the synthetic generator's world, camera and
renderer become a simulator: each action moves the robot (0.2 s per step), the next frame is rendered from the
new pose, and a dog-sized footprint collides with non-traversable objects and ground. Heavy imports (cv2,
matplotlib) stay inside the functions that need them.
"""
