"""Guidance: image/text encoders (CLIP, the bundled model) and the TextDeformer losses."""
