"""Features from sensor data: LiDAR boxes, corners (median, ABP, L-shape), QR codes."""
