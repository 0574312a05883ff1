"""LeRobot datasets (v2.1 and v3.0), all in one package.

- :mod:`~calibra_engine.formats.lerobot.layout`: ``meta/`` and data-file layout, key resolution
- :mod:`~calibra_engine.formats.lerobot.arrow_columns`: Arrow column conversion
- :mod:`~calibra_engine.formats.lerobot.read`: the in-memory loader (``load_lerobot``)
- :mod:`~calibra_engine.formats.lerobot.chunks`: the streamed, chunked plan
- :mod:`~calibra_engine.formats.lerobot.incremental`: episodes of a dataset being recorded (watch)
- :mod:`~calibra_engine.formats.lerobot.write`: the v3.0 writer
- :mod:`~calibra_engine.formats.lerobot.export`: the filtered-copy export of a coreset
"""
