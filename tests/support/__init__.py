"""What several test folders share: closed-loop harnesses of the controller library, an offboard
client of the plant's autopilot, real service/plant processes, an MQTT broker, the plant fuzzer.

Importable as ``support`` because pytest puts ``tests/`` on ``sys.path`` (``pythonpath`` in
pyproject.toml); the test folders themselves stay packages-free (``--import-mode=importlib``).
"""
