"""The recorder, player and Foxglove bridge nodes."""
