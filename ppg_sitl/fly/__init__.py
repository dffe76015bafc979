"""``ppg-sitl fly``: headless flights for CI and campaigns (see run.py, report.py).

The names below are imported at first use: ``ppg-sitl run`` builds the fly verb's parser
(ppg_sitl.fly.cli) and should not pay for the flight code's imports at its start."""

_WHERE = {"fly": "run", "FlyError": "run", "Report": "report", "Mission": "missionfile",
          "MissionFileError": "missionfile", "load_mission": "missionfile"}

__all__ = ["fly", "FlyError", "Mission", "MissionFileError", "Report", "load_mission"]


def __getattr__(name):
    mod = _WHERE.get(name)
    if mod is None:
        raise AttributeError(f"module 'ppg_sitl.fly' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(f"ppg_sitl.fly.{mod}"), name)
    globals()[name] = value
    return value
