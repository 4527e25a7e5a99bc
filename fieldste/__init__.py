"""fieldste science core: plume and sensor models, particle filter, belief features, rewards, environments,
policies, evaluation. Pure and vectorised; no device I/O. Conventions: docs/conventions.md."""

__version__ = "0.1.0"
