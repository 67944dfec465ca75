"""Simulated training data: SUMO scenes in the Argoverse 2 layout, and dataset summaries."""

from lonplan.datagen.generate import GeneratorSettings, generate_dataset
from lonplan.datagen.info import DatasetSummary, dataset_summary

__all__ = ["DatasetSummary", "GeneratorSettings", "dataset_summary", "generate_dataset"]
