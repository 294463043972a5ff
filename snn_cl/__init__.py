"""snn_cl."""
