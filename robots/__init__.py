"""Robot descriptions used by go1-stl (one package per robot)."""
