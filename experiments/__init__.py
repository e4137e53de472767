"""Launchable experiments; each file carries its launch command in its docstring."""
