"""Model files (SDFormat, package.xml) of drake_suture; installed as ``drake_suture.models``."""
