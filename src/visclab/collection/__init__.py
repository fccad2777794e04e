"""collection subpackage."""
