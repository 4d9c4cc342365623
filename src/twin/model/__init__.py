"""MJCF ⇄ TwinModel: the contract of names a model file must hold, declared design variables, the
design table (where every value a design writes lives in the spec, the compiled model and MJWarp),
the writer and the compiled-model checks, the statics that give springs their rest lengths, the
model's files and exact export, and the catalogue of shipped models (twin.model.twin_model)."""
