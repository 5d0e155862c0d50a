"""Evaluation: mesh metrics, CLIP R-precision, sweeps over manifests, and the stage benchmark."""
