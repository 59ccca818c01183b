"""Mesh post-processing: split the object from the hand (:mod:`hhor.post.split`), fill its holes (:mod:`hhor.post.fill`)."""

from hhor.post.fill import fill_holes, fill_mesh
from hhor.post.split import split_mesh, split_object

__all__ = ["fill_holes", "fill_mesh", "split_mesh", "split_object"]
