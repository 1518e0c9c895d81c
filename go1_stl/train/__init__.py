"""Go1 training with STL-PbRL on rsl-rl's PPO: config, reward composition, the training loop,
checkpoints."""
