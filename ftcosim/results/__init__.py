"""What a run's results say: broken constraints (``constraints``) and figures (``plot``).

May import the master's public API only; the command line uses it.
"""
