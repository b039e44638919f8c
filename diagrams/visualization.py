"""What the Meshcat view shows and how often."""

import dataclasses as dc

from hosc.validation import check_range


@dc.dataclass
class VisualizationConfig:
    # Meshcat publish period [s] (also the frame period of an HTML recording).
    publish_period: float = 1.0 / 32.0
    # Draw contact forces as arrows.
    publish_contacts: bool = True

    def validate(self, prefix: str = "visualization") -> None:
        check_range(f"{prefix}.publish_period", self.publish_period, 0.0, 1.0, low_open=True)
