"""Workflows that compose a whole campaign from the layers below (ingest, model, calib, reports)."""
