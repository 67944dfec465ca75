"""Figures: scenes with an actor's candidate paths and cell labels (paper Figure 3)."""

from lonplan.viz.scene_plot import (
    choose_actor,
    plot_scene,
    plot_scene_to_file,
    save_figure,
)

__all__ = ["choose_actor", "plot_scene", "plot_scene_to_file", "save_figure"]
