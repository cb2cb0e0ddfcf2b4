"""Files: the lab's state file, the CMP library, atomic writes."""
