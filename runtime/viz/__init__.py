"""The live 3D view (Rerun): `--viz save:FILE.rrd | web | connect:HOST:PORT` and the official `rerun_*` keys.

`options` parses the choice and imports nothing heavy; `events` are the frozen records the
run hands over; `logger` runs them off the frame loop (bounded queue, one thread, drops
counted); `scene` maps them onto Rerun entities and is the only importer of `rerun`;
`recorded` and `live` turn a recorded run's steps and a live loop's frames into events.
"""
