"""``teleop report``: what a results folder holds, read back, and one HTML page of it."""
