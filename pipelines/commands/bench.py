"""``skyrange bench``: the night benchmark (:mod:`pipelines.bench`)."""

from pipelines.bench import register

__all__ = ["register"]
