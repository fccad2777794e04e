"""Export sessions to formats other tools read: ``visclab export lerobot`` writes a
LeRobotDataset v3.0 (``docs/export.md`` maps every field).

Modules, one job each: :mod:`.sources` picks the episodes of the sessions,
:mod:`.episode` reads one episode's frames, state and labels through the episode log's
reader, :mod:`.resample` puts the state on the frame times, :mod:`.video` encodes the
camera, :mod:`.stats` computes the statistics, :mod:`.lerobot_format` holds the layout's
facts (paths, features, tables) and :mod:`.lerobot` writes the folder.
"""
