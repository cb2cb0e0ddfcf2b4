"""The one owner of learning state: the engine thread, its commands and snapshots, the lab and what it runs."""
