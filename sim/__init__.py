"""MAVLink fixed-wing simulator: many unicycle vehicles, each a MAVLink 2 system."""
