"""Shared machinery of the sb3_hpg algorithms (homomorphism module, encoder, augmentation, buffer, noise)."""
