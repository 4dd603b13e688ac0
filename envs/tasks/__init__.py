"""Tasks: what a robot is to the data and the model (:class:`Task`, its state layout and the plug-in registry in
``task``) and the built-in robots (``ant``, ``anymal`` with ``anymal_physics`` and ``assets/``, ``halfcheetah``,
``gym_physics``).

Imports nothing from the other rooms of :mod:`envs` (:mod:`worldmodel` only).
"""
