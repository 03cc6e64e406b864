"""
``rps-force-fleet``: many bags replayed in parallel into one table (docs/interfaces.md 3.6).

A bag is the unit of work (the cycle carries state from message to message): each is
replayed by :func:`~rps_force_monitor.bag.replay.replay` in a task of its own, on local
processes or a Ray cluster, and gives one row of ``fleet.csv`` / ``fleet.parquet``.

- :mod:`.bags`: finding the bags under the inputs, each bag's file signature;
- :mod:`.table`: the table's columns, a row from a replay's summary, the journal of
  finished rows, the CSV and parquet files;
- :mod:`.task`: the one per-bag function both executors run;
- :mod:`.runner`: the executors (a process pool, Ray) and the progress meter;
- :mod:`.picture`: ``fleet.png``;
- :mod:`.cli`: the command.

This layer stands beside :mod:`rps_force_monitor.bag`, whose replay it runs: no rclpy.
Ray, pyarrow and matplotlib are imported only when used (the ``fleet`` extra).
"""
