"""Model loading: placeholder, replaced in the next commit."""

from shadowmatch.worker.loaders.loading import MESH_SUFFIXES, detect_format, load_model

__all__ = ["MESH_SUFFIXES", "detect_format", "load_model"]
