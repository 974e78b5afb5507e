"""Monocular SLAM backends (own OpenCV SLAM, ORB-SLAM3) and their evaluation."""
