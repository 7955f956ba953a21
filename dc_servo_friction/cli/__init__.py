"""The `dc-servo` command line."""
