"""MJCF ⇄ TwinModel: the contract of names a model file must hold, declared design variables,
the statics that give springs their rest lengths, and writing a design into a spec or an export."""
