"""Contributor tools: the CI gates runner and the scripts behind the tables in docs/."""
