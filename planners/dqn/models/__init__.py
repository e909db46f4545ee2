"""Shipped DQN models (safetensors weights + JSON metadata), included as package data."""
