"""The live 3D view (Rerun): `--viz save:FILE.rrd | web | connect:HOST:PORT` and the official `rerun_*` keys.

`options` parses the choice and imports nothing heavy; `events` are the frozen records the
run hands over; `logger` takes them off the frame loop (bounded queue, drops counted) to the
view's own process, `process`, the only one that imports `rerun`; `scene` maps them onto
Rerun entities there; `recorded` and `live` turn a recorded run's steps and a live loop's
frames into events.
"""
