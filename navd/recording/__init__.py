"""navd/recording."""
