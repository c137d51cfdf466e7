"""Camera model, rays and rigid transforms."""
