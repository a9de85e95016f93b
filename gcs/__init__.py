"""Ground-control side: MAVLink links, mission transfer, replay, and the `gcs` command line."""
