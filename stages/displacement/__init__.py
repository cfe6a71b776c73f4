"""Cross-station displacement (SPEC §7): the rover's motion between two stations from shared features."""
