"""Targets and flows: same- or cross-station decision, visibility, next-station advice, hand-off."""
