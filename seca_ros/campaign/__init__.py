"""Campaigns: many bags analyzed as one (INTERFACES.md ``seca analyze BAG [BAG ...]``).

- :mod:`seca_ros.campaign.task`: what one bag is, and the one task function
  :func:`~seca_ros.campaign.task.analyze_bag` that does the whole per-bag work, used by
  the single-bag ``seca analyze``, the local worker processes and Dask alike;
- :mod:`seca_ros.campaign.runner`: runs the task over many bags on local worker
  processes or a Dask distributed cluster, with progress;
- :mod:`seca_ros.campaign.files`: ``campaign.csv``, ``engagements.csv`` and
  ``campaign.png``.

Nothing here imports rclpy: worker processes never load ROS.
"""
