"""Session folders and exports."""
