"""ppg-sitl: software-in-the-loop UAV powered paraglider.

The Ochi & Watanabe (2011) 8-degree-of-freedom two-body model, stepped in real
time or lock-step and spoken over MAVLink 2.
"""

__version__ = "0.1.0"
