"""Training: the trainer loop, greedy evaluation, TensorBoard logging, checkpoints."""
