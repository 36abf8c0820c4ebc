"""``hil campaign``: Monte Carlo sweeps of a stack, every run an MCAP file judged by ``hil check``.

spec.py reads the campaign file and expands it into runs, run.py is one run (the task a worker
executes), execute.py fans the runs out over Ray (or runs them one after another), results.py
writes results.csv and report.md, command.py is the subcommand.
"""

EXECUTORS = ("sim", "lockstep")
"""How a worker runs one run: ``hil sim`` in process, or a lockstep ``hil up`` on its own port."""
