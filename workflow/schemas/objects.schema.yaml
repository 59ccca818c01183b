$schema: "https://json-schema.org/draft/2020-12/schema"
description: one row of the objects sheet (config/objects.tsv)
type: object
required: [id, name, subset, has_gt, source]
properties:
  id: {type: string, pattern: "^[a-z0-9][a-z0-9_]*$", description: "slug used in file paths"}
  name: {type: string}
  subset: {enum: [daily, sculpture]}
  has_gt: {type: boolean}
  source: {type: string, description: "procedural:<recipe>, a mesh file, or a capture directory"}
  overrides: {type: string, description: "optional per-object config values: section.key=value; ..."}
