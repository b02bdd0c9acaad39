"""Closed-loop driving in a simulator: the adapter, a tracking controller, the planners, metrics, runner."""
