"""``loiter-sitl serve``: the ground station as a long-running operator service.

audit.py    the append-only audit log (JSON lines, flushed and synced per line)
desk.py     operator commands on the running guidance, each answered at once
view.py     what the operator sees: the corridor drawn once, the fleet every frame
service.py  the thin loop: simulator, MAVLink station and desk, in a thread
app.py      the HTTP API, the WebSocket and the web page (FastAPI on uvicorn)
"""
