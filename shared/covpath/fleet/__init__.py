"""Fleets in shared airspace: many missions planned at once, deconflicted in 4D against each other and
other operators' ASTM F3548 operational intents, with node times as the vehicle flies them.

- :mod:`covpath.fleet.model`: the fleet job (missions with departure windows and priorities, zone sets,
  external intents, separation, the cell-load limit);
- :mod:`covpath.fleet.deconflict`: the strategy (prioritised planning in space-time: delay, then
  re-route around the flights active meanwhile) and the conflict check;
- :mod:`covpath.fleet.output`: the fleet as GeoJSON (time per node), its intents and missions.
"""

from covpath.fleet.deconflict import FleetResult, MissionResult, Volume, conflicts, pieces, plan_fleet
from covpath.fleet.model import MAX_MISSIONS, FleetMission, FleetRequest, Separation

__all__ = ["MAX_MISSIONS", "FleetMission", "FleetRequest", "FleetResult", "MissionResult", "Separation",
           "Volume", "conflicts", "pieces", "plan_fleet"]
