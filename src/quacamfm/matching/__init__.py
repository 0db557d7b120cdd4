"""Correspondences between images (key points and matches), for guidance and geometry."""
