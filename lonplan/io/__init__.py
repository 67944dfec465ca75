"""Readers and writers of scene sources: Argoverse 2, CommonRoad, lonplan datasets."""

from lonplan.io.sources import Layout, Source, find_sources, iter_scenes, load_scenes

__all__ = ["Layout", "Source", "find_sources", "iter_scenes", "load_scenes"]
