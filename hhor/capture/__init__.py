"""Synthetic HOD captures: objects, rendering, grasp and trajectory."""
