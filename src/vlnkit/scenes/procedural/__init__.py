"""Procedural houses: seeded multi-room buildings with objects, nav-graphs and renders."""
