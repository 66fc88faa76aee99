//! `#[derive(Message)]` and `#[derive(Fields)]` for DART messages (`dart_framework::msg`).
//!
//! Both take a `#[repr(C)]` struct with named fields and generate
//!
//! * `Fields`: `walk` and `walk_mut` over **every** field, in declaration order, each
//!   named after its field, so that no field can be left out of recordings, replay
//!   comparison, CSV and schemas;
//! * `PlainData` (an unsafe marker of `dart_framework::msg`), with a compile-time check
//!   that every field's type is itself `PlainData` (scalars, fixed arrays, `Bytes<N>`,
//!   nalgebra vectors and quaternions of `f64`, other derived structs).
//!
//! `#[derive(Message)]` with `#[message(name = "Pose")]` also generates `Message`
//! (`NAME`, and `IPC = true`: the type may cross processes) and iceoryx2's
//! `ZeroCopySend` with `type_name()` = the message name, so that processes built from
//! different crates agree on the type's identity.
//!
//! Refused with a compile error: enums, unions, tuple and unit structs, generic structs,
//! and structs without `#[repr(C)]` (or with `packed`).

use proc_macro::TokenStream;
use proc_macro2::{Span, TokenStream as Tokens, TokenTree};
use quote::{quote, quote_spanned};
use syn::ext::IdentExt;
use syn::spanned::Spanned;
use syn::{Data, DeriveInput, Error, LitStr, parse_macro_input};

/// `Fields` + `PlainData` + `Message` + `ZeroCopySend`; needs `#[message(name = "...")]`.
#[proc_macro_derive(Message, attributes(message))]
pub fn derive_message(input: TokenStream) -> TokenStream {
    let input = parse_macro_input!(input as DeriveInput);
    expand(&input, true)
        .unwrap_or_else(Error::into_compile_error)
        .into()
}

/// `Fields` + `PlainData`, for structs nested in messages.
#[proc_macro_derive(Fields)]
pub fn derive_fields(input: TokenStream) -> TokenStream {
    let input = parse_macro_input!(input as DeriveInput);
    expand(&input, false)
        .unwrap_or_else(Error::into_compile_error)
        .into()
}

fn expand(input: &DeriveInput, message: bool) -> syn::Result<Tokens> {
    let what = if message { "Message" } else { "Fields" };
    let fields = match &input.data {
        Data::Struct(s) => match &s.fields {
            syn::Fields::Named(n) => &n.named,
            other => {
                return Err(Error::new(
                    other.span(),
                    format!(
                        "#[derive({what})] needs a struct with named fields: they name the \
                         recorded columns (`pose.p_fixed.x`)"
                    ),
                ));
            }
        },
        Data::Enum(e) => return Err(not_a_struct(e.enum_token.span, what)),
        Data::Union(u) => return Err(not_a_struct(u.union_token.span, what)),
    };
    if !input.generics.params.is_empty() {
        return Err(Error::new(
            input.generics.span(),
            format!("#[derive({what})] does not support generic structs"),
        ));
    }
    check_repr_c(input, what)?;
    let ident = &input.ident;
    let names: Vec<_> = fields.iter().filter_map(|f| f.ident.as_ref()).collect();
    let labels: Vec<LitStr> = names
        .iter()
        .map(|n| LitStr::new(&n.unraw().to_string(), n.span()))
        .collect();
    for l in &labels {
        if !ros2_field_name(&l.value()) {
            return Err(Error::new(
                l.span(),
                format!(
                    "field `{}`: not a ROS 2 field name, which logs and live views need \
                     (lowercase `[a-z][a-z0-9_]*`, no `__`, no trailing `_`)",
                    l.value()
                ),
            ));
        }
    }
    let types: Vec<&syn::Type> = fields.iter().map(|f| &f.ty).collect();
    let asserts = fields.iter().map(|f| {
        let ty = &f.ty;
        quote_spanned! {ty.span()=> plain::<#ty>(); }
    });
    // the type name in schemas: the message's NAME, or the struct's own name
    let type_name = if message {
        message_name(input)?
    } else {
        let n = ident.unraw().to_string();
        if !ros2_type_name(&n) {
            return Err(Error::new(
                ident.span(),
                format!(
                    "#[derive(Fields)] on `{n}`: the name must be a ROS 2 message name \
                     ([A-Z][A-Za-z0-9]*), the nested type's name in logs"
                ),
            ));
        }
        LitStr::new(&n, ident.span())
    };
    let fm = quote!(::dart_framework::msg);
    let mut out = quote! {
        impl #fm::Fields for #ident {
            fn walk(&self, w: &mut dyn #fm::Walker) {
                #( w.enter(#labels); #fm::Fields::walk(&self.#names, w); w.leave(); )*
            }
            fn walk_mut(&mut self, w: &mut dyn #fm::WalkerMut) {
                #( w.enter(#labels); #fm::Fields::walk_mut(&mut self.#names, w); w.leave(); )*
            }
            fn describe() -> #fm::Shape {
                #fm::Shape::Struct {
                    name: #type_name,
                    fields: ::std::vec![ #( (#labels, <#types as #fm::Fields>::describe()), )* ],
                }
            }
        }
        // SAFETY: `#[repr(C)]` (checked by the derive) and every field is `PlainData`
        // (checked below at compile time), so the struct is plain data too.
        unsafe impl #fm::PlainData for #ident {}
        const _: () = {
            fn plain<T: #fm::PlainData>() {}
            #[allow(dead_code)]
            fn every_field_is_plain_data() { #( #asserts )* }
        };
    };
    if message {
        let name = type_name;
        out.extend(quote! {
            impl #fm::Message for #ident {
                const NAME: &'static str = #name;
                const IPC: bool = true;
            }
            // SAFETY (iceoryx2's contract for `ZeroCopySend`): the type is `#[repr(C)]`
            // (uniform layout in every process), `Copy` (no `Drop`, so it owns no heap
            // memory) and made only of `PlainData` fields (no pointer, reference, file
            // descriptor or index into memory outside the value). Its name is the
            // message's stable NAME, the same in every crate that defines it.
            unsafe impl #fm::ZeroCopySend for #ident {
                unsafe fn type_name() -> &'static str {
                    #name
                }
            }
        });
    }
    Ok(out)
}

fn not_a_struct(span: Span, what: &str) -> Error {
    Error::new(
        span,
        format!("#[derive({what})] supports structs with named fields only"),
    )
}

/// `#[repr(C)]` (possibly with `align(N)`) is required; `packed` is refused (fields
/// could be unaligned, and the walker hands out references to them).
fn check_repr_c(input: &DeriveInput, what: &str) -> syn::Result<()> {
    let mut c = false;
    for a in input.attrs.iter().filter(|a| a.path().is_ident("repr")) {
        for t in a.meta.require_list()?.tokens.clone() {
            if let TokenTree::Ident(i) = t {
                if i == "C" {
                    c = true;
                } else if i == "packed" {
                    return Err(Error::new(
                        i.span(),
                        format!(
                            "#[derive({what})] refuses `#[repr(packed)]`: fields must stay aligned"
                        ),
                    ));
                }
            }
        }
    }
    if c {
        Ok(())
    } else {
        Err(Error::new(
            input.ident.span(),
            format!(
                "#[derive({what})] needs `#[repr(C)]` on `{}`: messages cross processes and \
                 are recorded, so their layout must be fixed",
                input.ident
            ),
        ))
    }
}

/// ROS 2 field names (rosidl): `[a-z][a-z0-9_]*`, no `__`, no trailing `_`.
fn ros2_field_name(n: &str) -> bool {
    n.starts_with(|c: char| c.is_ascii_lowercase())
        && n.chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
        && !n.contains("__")
        && !n.ends_with('_')
}

/// ROS 2 message names (rosidl): `[A-Z][A-Za-z0-9]*`.
fn ros2_type_name(n: &str) -> bool {
    n.starts_with(|c: char| c.is_ascii_uppercase()) && n.chars().all(|c| c.is_ascii_alphanumeric())
}

/// The `name` of `#[message(name = "...")]`: a ROS 2 message name, `[A-Z][A-Za-z0-9]*`
/// (it names the schema `dart_msgs/msg/NAME` in logs and live views).
fn message_name(input: &DeriveInput) -> syn::Result<LitStr> {
    let mut name: Option<LitStr> = None;
    for a in input.attrs.iter().filter(|a| a.path().is_ident("message")) {
        a.parse_nested_meta(|m| {
            if m.path.is_ident("name") {
                name = Some(m.value()?.parse()?);
                Ok(())
            } else {
                Err(m.error("unknown `message` attribute; expected `name = \"...\"`"))
            }
        })?;
    }
    let Some(name) = name else {
        return Err(Error::new(
            input.ident.span(),
            format!(
                "#[derive(Message)] needs `#[message(name = \"...\")]` on `{}`: the stable \
                 name used in graph checks, logs and across processes",
                input.ident
            ),
        ));
    };
    let v = name.value();
    if !ros2_type_name(&v) {
        return Err(Error::new(
            name.span(),
            format!(
                "message name `{v}` must be a ROS 2 message name: an upper-case ASCII letter, \
                 then letters and digits (it names the schema `dart_msgs/msg/{v}` in logs)"
            ),
        ));
    }
    Ok(name)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(src: &str, message: bool) -> String {
        let input: DeriveInput = syn::parse_str(src).expect("test input parses");
        match expand(&input, message) {
            Ok(t) => panic!("expected an error, got {t}"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn refuses_a_struct_without_repr_c() {
        let e = err("#[message(name = \"P\")] struct P { a: f64 }", true);
        assert!(e.contains("needs `#[repr(C)]` on `P`"), "{e}");
        let e = err("#[repr(C, packed)] struct P { a: f64 }", false);
        assert!(e.contains("refuses `#[repr(packed)]`"), "{e}");
        let e = err("#[repr(transparent)] struct P { a: f64 }", false);
        assert!(e.contains("needs `#[repr(C)]`"), "{e}");
    }

    #[test]
    fn refuses_tuple_unit_enum_and_generic_types() {
        for src in ["#[repr(C)] struct T(f64);", "#[repr(C)] struct U;"] {
            let e = err(src, false);
            assert!(e.contains("needs a struct with named fields"), "{src}: {e}");
        }
        let e = err("#[repr(C)] enum E { A }", false);
        assert!(e.contains("structs with named fields only"), "{e}");
        let e = err("#[repr(C)] struct G<T> { a: T }", false);
        assert!(e.contains("does not support generic structs"), "{e}");
    }

    #[test]
    fn a_message_needs_a_valid_name() {
        let e = err("#[repr(C)] struct P { a: f64 }", true);
        assert!(
            e.contains("needs `#[message(name = \"...\")]` on `P`"),
            "{e}"
        );
        let e = err(
            "#[repr(C)] #[message(name = \"a b\")] struct P { a: f64 }",
            true,
        );
        assert!(e.contains("message name `a b`"), "{e}");
        let e = err(
            "#[repr(C)] #[message(title = \"P\")] struct P { a: f64 }",
            true,
        );
        assert!(e.contains("unknown `message` attribute"), "{e}");
        for bad in ["pose", "My_Pose", "P-1"] {
            let e = err(
                &format!("#[repr(C)] #[message(name = \"{bad}\")] struct P {{ a: f64 }}"),
                true,
            );
            assert!(e.contains("must be a ROS 2 message name"), "{bad}: {e}");
        }
    }

    #[test]
    fn field_and_struct_names_must_be_ros2_names() {
        for f in ["Big", "a__b", "a_", "_a", "x\u{e9}"] {
            let e = err(&format!("#[repr(C)] struct P {{ {f}: f64 }}"), false);
            assert!(e.contains("not a ROS 2 field name"), "{f}: {e}");
        }
        let e = err("#[repr(C)] struct inner_t { a: f64 }", false);
        assert!(e.contains("must be a ROS 2 message name"), "{e}");
        let input: DeriveInput =
            syn::parse_str("#[repr(C)] struct P2 { a_1: f64, r#type: u8 }").expect("parses");
        let t = expand(&input, false)
            .expect("valid names expand")
            .to_string();
        assert!(t.contains("name : \"P2\""), "{t}");
    }

    #[test]
    fn walks_every_field_in_declaration_order() {
        let input: DeriveInput =
            syn::parse_str("#[repr(C, align(8))] struct P { b: u8, r#type: f64, a: u32 }")
                .expect("parses");
        let t = expand(&input, false).expect("expands").to_string();
        let at = |s: &str| t.find(s).unwrap_or_else(|| panic!("{s} missing in {t}"));
        assert!(
            at("\"b\"") < at("\"type\"") && at("\"type\"") < at("\"a\""),
            "{t}"
        );
        // walk and walk_mut: each field entered twice
        assert_eq!(t.matches("w . enter").count(), 6, "{t}");
    }
}
