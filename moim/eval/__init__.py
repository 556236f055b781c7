"""Evaluation: how well a policy imitates, in physical units, beside its baselines.

``metrics`` (pure functions of arrays), ``report`` (metrics.json from Rollouts), ``plots``
(PNG), ``render`` (MP4), ``report_page`` (report.html, with :mod:`moim.viewer`'s 3D
replay), ``controllers`` (rollouts of policies and PD replay), ``cli``
(``python -m moim.eval``). Importing this package imports no heavy library.
"""
