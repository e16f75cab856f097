from wpt.cli import entry

entry()
