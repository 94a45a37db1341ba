"""Learning: navigation networks, shard datasets, augmentation, training with checkpoints."""
