"""The bundled default structure (tank.stl, made by make_tank.py) and robot (robots/)."""
