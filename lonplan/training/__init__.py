"""Training data (samples in shards), their loader, and the trainer of LaneOccupancyNet."""
