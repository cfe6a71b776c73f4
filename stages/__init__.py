"""mastaim stages: one package per pipeline stage."""
