$schema: "https://json-schema.org/draft/2020-12/schema"
description: hhor pipeline configuration (config/config.yaml)
type: object
additionalProperties: false
required: [dataset, hand, synthesize, frames]
properties:
  dataset:
    type: object
    additionalProperties: false
    required: [objects, synthetic_root]
    properties:
      objects: {type: string, description: "objects sheet (TSV)"}
      synthetic_root: {type: string}
      only: {type: array, items: {type: string}, default: []}
  hand:
    type: object
    additionalProperties: false
    properties:
      side: {enum: [right, left]}
      model_path: {type: ["string", "null"]}
  synthesize:
    type: object
    additionalProperties: false
    properties:
      width: {type: integer, minimum: 64}
      height: {type: integer, minimum: 64}
      fps: {type: number, exclusiveMinimum: 0}
      duration_s: {type: number, exclusiveMinimum: 0}
      speed: {type: number, exclusiveMinimum: 0}
      slip_mm: {type: number, minimum: 0}
      slip_deg: {type: number, minimum: 0}
      hand_mesh: {enum: [own, webxr]}
      webxr_hand_dir: {type: string}
      object_size: {type: ["number", "null"], exclusiveMinimum: 0}
      hand_distance_m: {type: number, exclusiveMinimum: 0.1}
      noise_sigma: {type: number, minimum: 0}
      seed: {type: integer}
  frames:
    type: object
    additionalProperties: false
    properties:
      fps: {type: number, exclusiveMinimum: 0}
      scale: {type: number, exclusiveMinimum: 0, maximum: 1}
