"""All concurrency lives here; the stages know nothing about it."""
