"""The agent: networks, distributions, the (c)RSSM world model, actor-critic and the
DreamerV3 update (docs/method.md sections 3-6 and 8). Pure functions of ModelConfig and
the context mode; nothing here reads a run directory or the command line."""
