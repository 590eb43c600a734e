"""Run directories on the host: the agent order, files and checkpoints, training,
evaluation and inference of a run, devices and the host allocator."""
