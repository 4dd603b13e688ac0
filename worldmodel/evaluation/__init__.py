"""A trained model measured: RMSE per forecast step and over 160 steps, uncertainty per step (``evaluate``), the
same metrics during training (``validation``), the reference uncertainty u_ref (``reference``) and the figures
(``plots``).

May import every room above except :mod:`worldmodel.training`.
"""
