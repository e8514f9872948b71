"""Airspace: UAS geographical zones (geozones) and routes around them.

- :mod:`covpath.airspace.zones`: the zone model (ED-269 / ED-318, GeoJSON, ASTM F3548 volumes all
  become :class:`~covpath.airspace.zones.Zone`);
- :mod:`covpath.airspace.parse`: the readers of those files;
- :mod:`covpath.airspace.space`: the zones of one flight on a map's grid, taken out of the feasible
  heights every planner uses;
- :mod:`covpath.airspace.route`: a 2D ground track around the zones for the paper's planners.
"""
