"""Defences against backdoored VLN models: safe loading, trigger search, run-time checks, mitigation."""
