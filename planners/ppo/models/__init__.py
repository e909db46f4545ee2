"""Shipped PPO actor models (safetensors weights + JSON metadata), included as package data."""
