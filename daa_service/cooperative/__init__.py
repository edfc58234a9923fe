"""Cooperative avoidance between equipped drones (seed 002): the sector manoeuvres (``sectors.py``), the
negotiation that agrees them (``negotiation.py``), the intent the peers share (``intent.py``: plain data and its
wire form) and the tick's cooperation role (``cooperation.py``). Pure: the intent travels on the status bus
(``status/``), and in the evaluation from one simulated vehicle to the other. docs/COOPERATIVE.md."""
