"""The localisation process: NAV200 codec and driver, and the service that publishes ``Pose2D``."""
