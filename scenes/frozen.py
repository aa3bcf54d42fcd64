"""The base of every scene model: frozen, strict, no unknown keys, no infinity or NaN."""

from pydantic import BaseModel, ConfigDict


class Frozen(BaseModel):
    """Frozen, strict, ``extra = "forbid"``; every float also has a finite bound."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)
