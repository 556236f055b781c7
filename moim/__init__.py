"""moim: make a robot arm imitate human arm motion.

Stages (one subpackage each) hand off through documented ``.npz`` files::

    video/mocap --pose/sources--> HumanMotion (.npz) --retarget--> ReferenceMotion (.npz)
        --envs + train--> run folder (checkpoints) --eval--> metrics.json, plots, video
"""

__version__ = "0.1.0"
