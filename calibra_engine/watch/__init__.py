"""Watch mode: score each episode of a recording session as soon as it is saved.

Python API (the inspector's live mode subscribes to it)::

    from calibra_engine.watch import Watcher

    watcher = Watcher("recordings/my_dataset", log="watch.jsonl")
    watcher.on_episode(lambda scored: print(scored.line))
    for scored in watcher.episodes(stop=stop_event):   # or watcher.run(stop=stop_event)
        ...

See docs/watch.md for the CLI (``calibra watch``), the ``--stream`` schemas and the log.
"""

from calibra_engine.watch.log import EpisodeLog
from calibra_engine.watch.scorer import EpisodeScore, IncrementalScorer, WatchSummary
from calibra_engine.watch.stream import StreamScorer, parse_stream_line
from calibra_engine.watch.watcher import ScoredEpisode, Watcher, WatchOptions

__all__ = [
    "EpisodeLog",
    "EpisodeScore",
    "IncrementalScorer",
    "ScoredEpisode",
    "StreamScorer",
    "WatchOptions",
    "WatchSummary",
    "Watcher",
    "parse_stream_line",
]
