"""``ppg-sitl fly``: headless flights for CI and campaigns (see run.py, report.py)."""

from ppg_sitl.fly.missionfile import Mission, MissionFileError, load_mission
from ppg_sitl.fly.report import Report
from ppg_sitl.fly.run import FlyError, fly

__all__ = ["fly", "FlyError", "Mission", "MissionFileError", "Report", "load_mission"]
