"""Evaluation: how well a policy imitates, in physical units, beside its baselines.

``metrics`` (pure functions of arrays), ``report`` (metrics.json from Rollouts), ``plots``
(PNG), ``render`` (MP4), ``controllers`` (rollouts of policies and PD replay), ``cli``
(``python -m moim.eval``). Importing this package imports no heavy library.
"""
