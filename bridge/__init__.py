"""Ground-station service: corridor geometry, reinsertion guidance and the MAVLink edge."""
