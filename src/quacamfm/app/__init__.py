"""The application: ``predict`` (a folder of photos to cameras), its exports, and the demo."""
