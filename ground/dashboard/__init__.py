"""The operator's live view of a mission, served by the ground station.

``frames`` (pure: the map and the frames, from MissionControl), ``feed`` (the live and
the recorded sources, and the recorder of ``dashboard.jsonl``), ``server`` (aiohttp: the
page, the event stream, the command API) and ``static/`` (the page itself). See
docs/dashboard.md.
"""
